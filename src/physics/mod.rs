//! Contact physics shared by the CPU reference and (as WGSL twins) the GPU pipeline.

pub mod contact;
pub mod time_scales;
pub mod triangle;
