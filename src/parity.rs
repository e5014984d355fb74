//! CPU-vs-GPU parity checks: the same seeded state through a WGSL stage and its CPU mirror.

use crate::cpu;
use crate::gpu::GpuContext;
use crate::gpu::free_fall::{FreeFallGpu, FreeFallParams};
use glam::Vec4;
use rand::{RngExt, SeedableRng};
use serde::Serialize;

/// One compared quantity. JSON shape read by checks: `{"quantity", "max_abs", "max_rel",
/// "tolerance", "pass"}`.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// What was compared, with its unit.
    pub quantity: String,
    /// Largest absolute deviation, in the quantity's unit.
    pub max_abs: f64,
    /// Largest deviation relative to the quantity's scale (largest magnitude seen).
    pub max_rel: f64,
    /// Allowed `max_abs`, in the quantity's unit.
    pub tolerance: f64,
    /// `max_abs <= tolerance`.
    pub pass: bool,
    /// Why the tolerance is what it is.
    pub reason: String,
}

/// A parity run.
#[derive(Debug, Clone, Serialize)]
pub struct ParityReport {
    /// Stage compared.
    pub stage: String,
    /// Adapter used.
    pub adapter: String,
    /// Spheres.
    pub count: usize,
    /// Steps.
    pub steps: u32,
    /// The checks.
    pub checks: Vec<Check>,
    /// All checks pass.
    pub pass: bool,
}

/// A seeded free-fall state: `n` spheres in a 0.1 m box, velocities up to 1 m/s.
pub fn seeded_free_fall_state(n: usize, seed: u64) -> (Vec<Vec4>, Vec<Vec4>) {
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    let pos = (0..n)
        .map(|_| {
            Vec4::new(
                rng.random_range(-0.05..0.05),
                rng.random_range(-0.05..0.05),
                rng.random_range(0.0..0.1),
                rng.random_range(1e-3..3e-3),
            )
        })
        .collect();
    let vel = (0..n)
        .map(|_| {
            Vec4::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                0.0,
            )
        })
        .collect();
    (pos, vel)
}

fn compare(quantity: &str, a: &[Vec4], b: &[Vec4], tolerance: f64, reason: &str) -> Check {
    let mut max_abs = 0.0f64;
    let mut scale = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        for k in 0..4 {
            max_abs = max_abs.max((f64::from(x[k]) - f64::from(y[k])).abs());
            scale = scale.max(f64::from(x[k]).abs());
        }
    }
    Check {
        quantity: quantity.to_string(),
        max_abs,
        max_rel: if scale > 0.0 { max_abs / scale } else { 0.0 },
        tolerance,
        pass: max_abs <= tolerance,
        reason: reason.to_string(),
    }
}

/// Free fall: `steps` steps of `n` seeded spheres on the GPU (state resident, one readback)
/// and through the CPU mirror, compared element by element.
///
/// Tolerance: each step does two f32 multiply-adds per component; a GPU may fuse them
/// (FMA), the CPU does not, so each may differ by up to one rounding (0.5 ulp of the
/// largest magnitude) per operation. Accumulated linearly over the steps, the bound is
/// `2 * steps * 2^-24 * scale`, scale = the largest |position| or |velocity| reached.
pub fn free_fall(ctx: &GpuContext, n: usize, steps: u32, dt: f32, seed: u64) -> ParityReport {
    let (p0, v0) = seeded_free_fall_state(n, seed);
    let params = FreeFallParams {
        gravity: [0.0, 0.0, -9.81],
        dt,
        count: n as u32,
        grid_x: 0,
        _pad: [0; 2],
    };
    let mut gpu = FreeFallGpu::new(ctx, params, &p0, &v0);
    gpu.step(steps);
    let (gp, gv) = gpu.read();

    let (mut cp, mut cv) = (p0, v0);
    for _ in 0..steps {
        cpu::free_fall::free_fall(&params, &mut cp, &mut cv);
    }
    let scale_of = |xs: &[Vec4]| {
        xs.iter()
            .map(|v| v.abs().max_element())
            .fold(0.0f32, f32::max) as f64
    };
    let ulp_bound = |scale: f64| 2.0 * f64::from(steps) * f64::from(f32::EPSILON) * 0.5 * scale;
    let why = "2 f32 roundings per step (FMA or not) x steps x 0.5 ulp of the largest magnitude";
    let checks = vec![
        compare("position (m)", &gp, &cp, ulp_bound(scale_of(&cp)), why),
        compare("velocity (m/s)", &gv, &cv, ulp_bound(scale_of(&cv)), why),
    ];
    let pass = checks.iter().all(|c| c.pass);
    ParityReport {
        stage: "free_fall".into(),
        adapter: ctx.describe(),
        count: n,
        steps,
        checks,
        pass,
    }
}
