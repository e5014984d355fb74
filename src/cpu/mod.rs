//! CPU mirrors of the WGSL stages: the same stage names, binding order and buffer names,
//! written loop-style so that a diff against the shader reads like a translation.
//! All arithmetic is f32, like the GPU.

pub mod dem;
pub mod free_fall;
pub mod neighbors;
