//! CPU mirrors of the WGSL stages: the same stage names, binding order and buffer names,
//! written loop-style so that a diff against the shader reads like a translation. Each
//! has a test that runs its stage alone on an adapter against it (tests/dem_parity.rs,
//! tests/free_fall_parity.rs). `dem` holds the CPU reference integrator itself, the
//! engine those mirrors and the whole pipeline are checked against.
//! All arithmetic is f32, like the GPU.

pub mod dem;
pub mod forces;
pub mod free_fall;
pub mod integrate;
pub mod neighbors;
pub mod pairs;
