//! Bench bodies; `benches/` only registers them (criterion), so the same code serves
//! `gpudem bench` once the step pipeline exists.

use crate::cpu;
use crate::gpu::GpuContext;
use crate::gpu::free_fall::{FreeFallGpu, FreeFallParams};
use crate::parity::seeded_free_fall_state;
use glam::Vec4;

fn params(n: usize) -> FreeFallParams {
    FreeFallParams {
        gravity: [0.0, 0.0, -9.81],
        dt: 1e-4,
        count: n as u32,
        grid_x: 0,
        _pad: [0; 2],
    }
}

/// CPU mirror of the free-fall stage: state for `n` spheres, stepped by the returned closure.
pub fn free_fall_cpu(n: usize) -> impl FnMut(u32) {
    let (mut p, mut v): (Vec<Vec4>, Vec<Vec4>) = seeded_free_fall_state(n, 1);
    let prm = params(n);
    move |steps| {
        for _ in 0..steps {
            cpu::free_fall::free_fall(&prm, &mut p, &mut v);
        }
    }
}

/// GPU free-fall stage: `steps` steps then a blocking wait, so the clock covers the work.
pub fn free_fall_gpu(ctx: &GpuContext, n: usize) -> impl FnMut(u32) + '_ {
    let (p, v) = seeded_free_fall_state(n, 1);
    let mut gpu = FreeFallGpu::new(ctx, params(n), &p, &v);
    move |steps| {
        gpu.step(steps);
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost");
    }
}
