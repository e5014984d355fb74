//! The first shader end to end: `shaders/free_fall.wgsl` against its CPU mirror and
//! against the closed form of semi-implicit Euler.

mod common;

use gpudem::cpu::free_fall::free_fall;
use gpudem::gpu::free_fall::{FreeFallGpu, FreeFallParams};
use gpudem::parity::{self, seeded_free_fall_state};

const DT: f32 = 1.0e-4;

fn params(n: usize) -> FreeFallParams {
    FreeFallParams {
        gravity: [0.0, 0.0, -9.81],
        dt: DT,
        count: n as u32,
        grid_x: 0,
        _pad: [0; 2],
    }
}

#[test]
fn free_fall_gpu_matches_cpu_mirror_over_1000_steps() {
    let Some(ctx) = common::gpu_or_skip("free_fall_gpu_matches_cpu_mirror_over_1000_steps") else {
        return;
    };
    let report = parity::free_fall(&ctx, 10_000, 1000, DT, 7);
    for c in &report.checks {
        eprintln!(
            "{}: max_abs {:.3e} (tolerance {:.3e}, {})",
            c.quantity, c.max_abs, c.tolerance, c.reason
        );
    }
    assert!(report.pass, "{report:#?}");
}

/// Semi-implicit Euler has the exact discrete solution
/// `x_n = x_0 + n dt v_0 + g dt^2 n (n + 1) / 2`, `v_n = v_0 + n g dt`.
/// Explicit Euler would give n (n - 1) / 2 instead: it differs by g dt^2 n = 9.8e-5 m after
/// 1000 steps, far above the f32 tolerance, so this test tells the two schemes apart.
fn closed_form_error(
    pos: &[glam::Vec4],
    vel: &[glam::Vec4],
    p0: &[glam::Vec4],
    v0: &[glam::Vec4],
    n: u32,
) -> (f64, f64) {
    let (g, dt, nf) = (-9.81f64, f64::from(DT), f64::from(n));
    let mut ex = 0.0f64;
    let mut ev = 0.0f64;
    for i in 0..pos.len() {
        for k in 0..3 {
            let gk = if k == 2 { g } else { 0.0 };
            let x = f64::from(p0[i][k])
                + nf * dt * f64::from(v0[i][k])
                + gk * dt * dt * nf * (nf + 1.0) / 2.0;
            let v = f64::from(v0[i][k]) + nf * gk * dt;
            ex = ex.max((f64::from(pos[i][k]) - x).abs());
            ev = ev.max((f64::from(vel[i][k]) - v).abs());
        }
        assert_eq!(pos[i].w, p0[i].w, "radius must be carried unchanged");
    }
    (ex, ev)
}

// Tolerance for f32 against the exact f64 value after 1000 steps: positions reach |x| <= 0.15 m
// and velocities |v| <= 1.01 m/s; two roundings per step of 0.5 ulp each, accumulated linearly:
// 1000 * 2 * 0.5 * 2^-23 * 0.15 = 1.8e-5 m and 1000 * 2^-23 * 1.01 = 1.2e-4 m/s.
const X_TOL: f64 = 1.8e-5;
const V_TOL: f64 = 1.2e-4;

#[test]
fn free_fall_cpu_mirror_is_semi_implicit_euler() {
    let (p0, v0) = seeded_free_fall_state(2000, 3);
    let (mut p, mut v) = (p0.clone(), v0.clone());
    for _ in 0..1000 {
        free_fall(&params(p.len()), &mut p, &mut v);
    }
    let (ex, ev) = closed_form_error(&p, &v, &p0, &v0, 1000);
    eprintln!("CPU vs closed form: position {ex:.3e} m, velocity {ev:.3e} m/s");
    assert!(
        ex < X_TOL && ev < V_TOL,
        "position {ex:.3e} m, velocity {ev:.3e} m/s"
    );
}

#[test]
fn free_fall_gpu_is_semi_implicit_euler() {
    let Some(ctx) = common::gpu_or_skip("free_fall_gpu_is_semi_implicit_euler") else {
        return;
    };
    let (p0, v0) = seeded_free_fall_state(2000, 4);
    let mut gpu = FreeFallGpu::new(&ctx, params(p0.len()), &p0, &v0);
    gpu.step(1000);
    let (p, v) = gpu.read();
    let (ex, ev) = closed_form_error(&p, &v, &p0, &v0, 1000);
    eprintln!("GPU vs closed form: position {ex:.3e} m, velocity {ev:.3e} m/s");
    assert!(
        ex < X_TOL && ev < V_TOL,
        "position {ex:.3e} m, velocity {ev:.3e} m/s"
    );
}

/// More spheres than 65535 workgroups of 64 can hold in one dimension: the dispatch must
/// split over y and still advance every sphere exactly once per step.
#[test]
fn free_fall_dispatch_splits_over_two_dimensions_beyond_the_per_dimension_limit() {
    let Some(ctx) = common::gpu_or_skip("free_fall_dispatch_splits_over_two_dimensions") else {
        return;
    };
    let per_dim = ctx.limits.max_compute_workgroups_per_dimension as usize;
    let n = per_dim * 64 + 1000;
    let bytes = n * 16;
    if bytes as u64 > ctx.limits.max_storage_buffer_binding_size {
        eprintln!(
            "adapter binding limit below {bytes} B; two-dimensional split not reachable here"
        );
        return;
    }
    let (grid_x, grid_y) = ctx.dispatch_grid(n as u32);
    assert!(
        grid_y > 1,
        "expected a 2-D grid for {n} spheres, got {grid_x}x{grid_y}"
    );
    let (p0, v0) = seeded_free_fall_state(n, 5);
    let mut gpu = FreeFallGpu::new(&ctx, params(n), &p0, &v0);
    gpu.step(3);
    let (gp, gv) = gpu.read();
    let (mut cp, mut cv) = (p0, v0);
    for _ in 0..3 {
        free_fall(&params(n), &mut cp, &mut cv);
    }
    // 3 steps: within 6 roundings of 0.5 ulp of the largest magnitude (|v| <= 1.01, |x| <= 0.1).
    let tol = 6.0 * 0.5 * f64::from(f32::EPSILON) * 1.01;
    let mut worst = 0.0f64;
    for i in 0..n {
        for k in 0..4 {
            worst = worst
                .max(f64::from((gp[i][k] - cp[i][k]).abs()))
                .max(f64::from((gv[i][k] - cv[i][k]).abs()));
        }
    }
    assert!(
        worst <= tol,
        "largest deviation {worst:.3e} > {tol:.3e} (a sphere missed or advanced twice?)"
    );
}
