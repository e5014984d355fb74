//! CPU mirror of `shaders/free_fall.wgsl`: semi-implicit Euler under gravity.

use crate::gpu::free_fall::FreeFallParams;
use glam::Vec4;

/// One step for every sphere: `v += g dt; x += v dt` (f32, as the shader).
/// `positions[i].w` (radius) and `velocities[i].w` are carried unchanged.
pub fn free_fall(params: &FreeFallParams, positions: &mut [Vec4], velocities: &mut [Vec4]) {
    let g = glam::Vec3::from_array(params.gravity);
    let count = params.count as usize;
    // A loop, not iterators: it keeps the mirror line-for-line comparable to the shader.
    for i in 0..count {
        let v = velocities[i].truncate() + g * params.dt;
        positions[i] = (positions[i].truncate() + v * params.dt).extend(positions[i].w);
        velocities[i] = v.extend(velocities[i].w);
    }
}
