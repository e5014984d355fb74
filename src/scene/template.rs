//! Clump templates: rigid unions of overlapping spheres approximating the seed's elliptical
//! cylinder (ellipse of axes L x W, extruded over T), with mass properties of the union.
//!
//! Placement (n >= 2): every sphere has radius T/2, so the thickness extent is exact;
//! centres lie in the mid-plane on the ellipse inset by T/2 (semi-axes L/2 - T/2 and
//! W/2 - T/2): n = 2 at the two ends of the long axis, n = 3 adds the centre, n = 4 the
//! four axis points, n = 5 the four axis points and the centre, n > 5 the centre and n - 1
//! points spread evenly in angle on the inset ellipse. A sphere union cannot have flat faces
//! or sharp edges, so with exact extents its volume falls short of pi/4 L W T (about -22 %
//! for the mean seed even with many spheres); the template reports both errors. n = 1 is
//! one volume-equivalent sphere (exact volume, extents error reported).
//!
//! Mass properties: the union is integrated on a voxel grid (cell-centre rule, overlaps
//! counted once), with the integration error estimated as the change from a grid twice as
//! coarse. The body frame is the principal frame (eigenvectors of the inertia tensor).

use faer::{Mat, Side};
use glam::{Mat3, Quat, Vec3};
use serde::Serialize;

/// One sphere of a clump, in the body (principal) frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Element {
    /// Centre relative to the clump's centre of mass, m.
    pub offset: [f32; 3],
    /// Radius, m.
    pub radius: f32,
}

/// A clump template with its mass properties.
#[derive(Debug, Clone, Serialize)]
pub struct ClumpTemplate {
    /// Spheres, body frame.
    pub elements: Vec<Element>,
    /// Density used, kg/m^3.
    pub density: f64,
    /// Volume of the sphere union, m^3.
    pub volume: f64,
    /// Mass = density x union volume, kg.
    pub mass: f64,
    /// Principal moments of inertia about the centre of mass, kg m^2 (ascending).
    pub inertia: [f64; 3],
    /// Volume of the shape approximated (pi/4 L W T), m^3.
    pub shape_volume: f64,
    /// (union - shape) / shape.
    pub volume_error: f64,
    /// Extents of the union along the principal axes, sorted descending, m.
    pub extents: [f64; 3],
    /// Extents of the shape (L, W, T sorted descending), m.
    pub shape_extents: [f64; 3],
    /// Relative extents errors, same order.
    pub extents_error: [f64; 3],
    /// Estimated relative error of the voxel integration of the volume.
    pub integration_error: f64,
}

/// Why a template could not be made.
#[derive(Debug, thiserror::Error)]
pub enum TemplateError {
    /// Bad dimensions or sphere count.
    #[error("template: {0}")]
    Invalid(String),
}

/// Volume, centre of mass and inertia tensor (about the COM) of a union of spheres at
/// unit density, on a grid of `n` cells along the longest side.
fn union_properties(spheres: &[(Vec3, f32)], n: usize) -> (f64, [f64; 3], [[f64; 3]; 3]) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for (c, r) in spheres {
        for k in 0..3 {
            lo[k] = lo[k].min(f64::from(c[k] - r));
            hi[k] = hi[k].max(f64::from(c[k] + r));
        }
    }
    let h = (0..3).map(|k| hi[k] - lo[k]).fold(0.0, f64::max) / n as f64;
    let counts: Vec<usize> = (0..3)
        .map(|k| (((hi[k] - lo[k]) / h).ceil() as usize).max(1))
        .collect();
    let sph: Vec<([f64; 3], f64)> = spheres
        .iter()
        .map(|(c, r)| {
            (
                [f64::from(c.x), f64::from(c.y), f64::from(c.z)],
                f64::from(*r).powi(2),
            )
        })
        .collect();
    // f64 accumulation: millions of cell contributions would lose digits in f32.
    let (mut v, mut s1, mut s2) = (0.0f64, [0.0f64; 3], [[0.0f64; 3]; 3]);
    let dv = h * h * h;
    for i in 0..counts[0] {
        let x = lo[0] + (i as f64 + 0.5) * h;
        for j in 0..counts[1] {
            let y = lo[1] + (j as f64 + 0.5) * h;
            for k in 0..counts[2] {
                let z = lo[2] + (k as f64 + 0.5) * h;
                let p = [x, y, z];
                if sph
                    .iter()
                    .any(|(c, r2)| (0..3).map(|q| (p[q] - c[q]).powi(2)).sum::<f64>() <= *r2)
                {
                    v += dv;
                    for a in 0..3 {
                        s1[a] += p[a] * dv;
                        for b in 0..3 {
                            s2[a][b] += p[a] * p[b] * dv;
                        }
                    }
                }
            }
        }
    }
    let com = [s1[0] / v, s1[1] / v, s1[2] / v];
    // Second moments about the COM, then the inertia tensor I = tr(S) 1 - S (plus the
    // h^2/12 per-cell self term, which is negligible but cheap to include).
    let mut s = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            s[a][b] = s2[a][b] - v * com[a] * com[b] + if a == b { v * h * h / 12.0 } else { 0.0 };
        }
    }
    let tr = s[0][0] + s[1][1] + s[2][2];
    let mut inertia = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            inertia[a][b] = if a == b { tr - s[a][b] } else { -s[a][b] };
        }
    }
    (v, com, inertia)
}

/// Build a template from spheres (shape-frame positions) of the given shape extents.
fn finish(
    spheres: Vec<(Vec3, f32)>,
    density: f64,
    shape_volume: f64,
    shape_extents: [f64; 3],
    grid: usize,
) -> ClumpTemplate {
    let (v, com, it) = union_properties(&spheres, grid);
    let (v_coarse, _, _) = union_properties(&spheres, grid / 2);
    let m = Mat::from_fn(3, 3, |a, b| it[a][b]);
    let evd = m
        .self_adjoint_eigen(Side::Lower)
        .expect("3x3 symmetric eigen");
    let s = evd.S().column_vector();
    let u = evd.U();
    let mut axes = Mat3::from_cols(
        Vec3::new(u[(0, 0)] as f32, u[(1, 0)] as f32, u[(2, 0)] as f32),
        Vec3::new(u[(0, 1)] as f32, u[(1, 1)] as f32, u[(2, 1)] as f32),
        Vec3::new(u[(0, 2)] as f32, u[(1, 2)] as f32, u[(2, 2)] as f32),
    );
    if axes.determinant() < 0.0 {
        axes.z_axis = -axes.z_axis; // keep a right-handed body frame
    }
    let to_body = axes.transpose();
    let c = Vec3::new(com[0] as f32, com[1] as f32, com[2] as f32);
    let elements: Vec<Element> = spheres
        .iter()
        .map(|(p, r)| Element {
            offset: (to_body * (*p - c)).to_array(),
            radius: *r,
        })
        .collect();
    let mut ext = [0.0f64; 3];
    for (k, x) in ext.iter_mut().enumerate() {
        let lo = elements
            .iter()
            .map(|e| f64::from(e.offset[k] - e.radius))
            .fold(f64::INFINITY, f64::min);
        let hi = elements
            .iter()
            .map(|e| f64::from(e.offset[k] + e.radius))
            .fold(f64::NEG_INFINITY, f64::max);
        *x = hi - lo;
    }
    ext.sort_by(|a, b| b.total_cmp(a));
    let mut se = shape_extents;
    se.sort_by(|a, b| b.total_cmp(a));
    ClumpTemplate {
        elements,
        density,
        volume: v,
        mass: v * density,
        inertia: [s[0] * density, s[1] * density, s[2] * density],
        shape_volume,
        volume_error: (v - shape_volume) / shape_volume,
        extents: ext,
        shape_extents: se,
        extents_error: [
            (ext[0] - se[0]) / se[0],
            (ext[1] - se[1]) / se[1],
            (ext[2] - se[2]) / se[2],
        ],
        integration_error: (v - v_coarse).abs() / v,
    }
}

/// Grid resolution of the voxel integration (cells along the longest side).
pub const GRID: usize = 64;

/// Template of an elliptical-cylinder seed: length `l`, width `w`, thickness `t` (m),
/// `n` spheres, `density` (kg/m^3), voxel `grid`.
pub fn seed_template(
    l: f64,
    w: f64,
    t: f64,
    n: u32,
    density: f64,
    grid: usize,
) -> Result<ClumpTemplate, TemplateError> {
    if !(l > 0.0 && w > 0.0 && t > 0.0 && l.is_finite() && w.is_finite() && t.is_finite()) {
        return Err(TemplateError::Invalid(format!(
            "dimensions L = {l}, W = {w}, T = {t} must be positive and finite"
        )));
    }
    if n == 0 {
        return Err(TemplateError::Invalid(
            "spheres = 0: a template needs at least one sphere".into(),
        ));
    }
    if w > l || t > w {
        return Err(TemplateError::Invalid(format!(
            "need L >= W >= T, got {l} >= {w} >= {t}"
        )));
    }
    let shape_volume = std::f64::consts::PI / 4.0 * l * w * t;
    let extents = [l, w, t];
    if n == 1 {
        let r = (3.0 * shape_volume / (4.0 * std::f64::consts::PI)).cbrt();
        return Ok(finish(
            vec![(Vec3::ZERO, r as f32)],
            density,
            shape_volume,
            extents,
            grid,
        ));
    }
    let r = t / 2.0;
    let (a, b) = (l / 2.0 - r, w / 2.0 - r);
    let p = |x: f64, y: f64| (Vec3::new(x as f32, y as f32, 0.0), r as f32);
    let spheres = match n {
        2 => vec![p(-a, 0.0), p(a, 0.0)],
        3 => vec![p(-a, 0.0), p(0.0, 0.0), p(a, 0.0)],
        4 => vec![p(-a, 0.0), p(a, 0.0), p(0.0, -b), p(0.0, b)],
        5 => vec![p(-a, 0.0), p(a, 0.0), p(0.0, -b), p(0.0, b), p(0.0, 0.0)],
        _ => {
            let mut v = vec![p(0.0, 0.0)];
            let ring = n - 1;
            for i in 0..ring {
                let th = 2.0 * std::f64::consts::PI * f64::from(i) / f64::from(ring);
                v.push(p(a * th.cos(), b * th.sin()));
            }
            v
        }
    };
    Ok(finish(spheres, density, shape_volume, extents, grid))
}

/// A single sphere of radius `r` as a template (for closed-form checks).
pub fn sphere_template(r: f64, density: f64, grid: usize) -> ClumpTemplate {
    let v = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    finish(vec![(Vec3::ZERO, r as f32)], density, v, [2.0 * r; 3], grid)
}

/// A template from explicit spheres (shape-frame positions, m), e.g. for tests of
/// asymmetric bodies. The reference shape is the union itself.
pub fn custom_template(spheres: &[([f32; 3], f32)], density: f64, grid: usize) -> ClumpTemplate {
    let s: Vec<(Vec3, f32)> = spheres
        .iter()
        .map(|(c, r)| (Vec3::from_array(*c), *r))
        .collect();
    let (v, _, _) = union_properties(&s, grid);
    let mut t = finish(s, density, v, [1.0; 3], grid);
    t.shape_extents = t.extents;
    t.extents_error = [0.0; 3];
    t
}

/// A uniformly random orientation from three uniform numbers in [0, 1) (Shoemake 1992).
pub fn random_orientation(u1: f32, u2: f32, u3: f32) -> Quat {
    let tau = std::f32::consts::TAU;
    let (s1, s2) = ((1.0 - u1).sqrt(), u1.sqrt());
    Quat::from_xyzw(
        s1 * (tau * u2).sin(),
        s1 * (tau * u2).cos(),
        s2 * (tau * u3).sin(),
        s2 * (tau * u3).cos(),
    )
    .normalize()
}
