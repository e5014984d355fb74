//! The analytic cases repeated on mesh walls (issue 16), on the CPU reference: the same
//! closed forms and tolerances as on the analytic plane, with the floor a triangulated
//! plate (its cells 10 mm, smaller than the sliding seed's path, so contacts cross edges and
//! vertices of valence 4 and 8), and impacts on a face, over a shared edge and over a
//! shared vertex of the plate, and on a convex edge and a corner of a triangulated cube.
//! The meshes go through the STL writer and reader.

use super::*;
use crate::physics::triangle::TriMesh;

fn from_triangles(tris: &[[[f32; 3]; 3]]) -> TriMesh {
    crate::scene::stl::parse(
        &crate::scene::stl::write(tris, true),
        "validate",
        crate::scene::stl::Units::Metre,
        &Default::default(),
    )
    .expect("a valid generated mesh")
}

/// A 100 mm square plate in z = 0 centred on the origin, 10 x 10 cells of 10 mm, each cut
/// along alternating diagonals.
pub(super) fn plate() -> TriMesh {
    let (n, h) = (10usize, 0.01f32);
    let mut tris = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let p = |di: usize, dj: usize| {
                [(i + di) as f32 * h - 0.05, (j + dj) as f32 * h - 0.05, 0.0]
            };
            if (i + j) % 2 == 0 {
                tris.push([p(0, 0), p(1, 0), p(1, 1)]);
                tris.push([p(0, 0), p(1, 1), p(0, 1)]);
            } else {
                tris.push([p(0, 0), p(1, 0), p(0, 1)]);
                tris.push([p(1, 0), p(1, 1), p(0, 1)]);
            }
        }
    }
    from_triangles(&tris)
}

/// A 20 mm cube [-0.02, 0]^3 of 12 triangles: its edge along x at y = z = 0 and its
/// corner at the origin are convex.
pub(super) fn cube_below_origin() -> TriMesh {
    let l = -0.02f32;
    let c = |x: bool, y: bool, z: bool| {
        [
            if x { 0.0 } else { l },
            if y { 0.0 } else { l },
            if z { 0.0 } else { l },
        ]
    };
    let (f, t) = (false, true);
    let quads = [
        [c(f, f, f), c(t, f, f), c(t, t, f), c(f, t, f)],
        [c(f, f, t), c(t, f, t), c(t, t, t), c(f, t, t)],
        [c(f, f, f), c(t, f, f), c(t, f, t), c(f, f, t)],
        [c(f, t, f), c(t, t, f), c(t, t, t), c(f, t, t)],
        [c(f, f, f), c(f, t, f), c(f, t, t), c(f, f, t)],
        [c(t, f, f), c(t, t, f), c(t, t, t), c(t, f, t)],
    ];
    let mut tris = Vec::new();
    for q in quads {
        tris.push([q[0], q[1], q[2]]);
        tris.push([q[0], q[2], q[3]]);
    }
    from_triangles(&tris)
}

/// The mesh cases on the CPU reference.
pub fn mesh_cases() -> Vec<Case> {
    mesh_cases_on(Engine::Cpu)
}

/// The mesh cases on `engine` (the names say which when it is the GPU pipeline).
pub fn mesh_cases_on(engine: Engine<'_>) -> Vec<Case> {
    let mut out = mesh_cases_inner(engine);
    if let Engine::Gpu(ctx, _) = engine {
        for c in &mut out {
            c.name = format!("{} [gpu: {}]", c.name, ctx.describe());
        }
    }
    out
}

fn mesh_cases_inner(engine: Engine<'_>) -> Vec<Case> {
    let e = 0.346;
    let mut out = Vec::new();
    let s2 = std::f32::consts::FRAC_1_SQRT_2;
    let s3 = 1.0 / 3f32.sqrt();
    let plane_duration = plate_impact(e, false, 1.0).1;
    for (what, floor, spot, away) in [
        (
            "a face",
            Floor::MeshPlate,
            Vec3::new(0.003, 0.006, 0.0),
            Vec3::Z,
        ),
        (
            "a shared edge",
            Floor::MeshPlate,
            Vec3::new(0.0, 0.005, 0.0),
            Vec3::Z,
        ),
        (
            "a shared vertex (valence 8)",
            Floor::MeshPlate,
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::Z,
        ),
        (
            "a convex edge (along its bisector)",
            Floor::MeshBox,
            Vec3::new(-0.01, 0.0, 0.0),
            Vec3::new(0.0, s2, s2),
        ),
        (
            "a convex corner (along its diagonal)",
            Floor::MeshBox,
            Vec3::ZERO,
            Vec3::splat(s3),
        ),
    ] {
        let (rebound, duration) = impact(engine, e, false, 1.0, floor, spot, away);
        out.push(relative_case(
            &format!("mesh: rebound/impact speed on {what}, e = {e}"),
            rebound,
            e,
            0.01,
            "ratio (the damping keeps e whatever the stiffness, so the duration below checks that the contact is counted once)",
        ));
        // The contact duration pins the count: Hertz's duration goes as k^(-2/5), so two
        // contacts (twice the stiffness) would last 2^(-2/5) = 0.76 of one.
        out.push(relative_case(
            &format!("mesh: contact duration on {what} / on the analytic plane"),
            duration / plane_duration,
            1.0,
            0.01,
            "ratio (a contact counted twice lasts 24 % less)",
        ));
    }
    out.extend(incline_cases_on(engine, Floor::MeshPlate, "mesh: "));
    // A mesh of its own material: the seed slides by the mesh's friction (0.3), not the
    // world's seed-wall pair (0.55, under which it would slide at 2.17 m/s^2).
    let (g, a, mu) = (9.81f64, 40f64.to_radians(), 0.3);
    let mut s = settled_seed_on(engine, 0.55, 0.0, Floor::MeshPlateOf { mu_s: mu });
    let (v1, t1) = tilt_and_run(&mut s, 40.0);
    let w = s.world();
    out.push(relative_case(
        "mesh of its own material (mu_s 0.3; the world's pair 0.55): incline 40 deg slides at g (sin a - mu cos a)",
        (f64::from(w.bodies[0].vel.x) - v1) / (w.time - t1),
        g * (a.sin() - mu * a.cos()),
        0.01,
        "m/s^2",
    ));
    out.extend(yielding_cases(engine));
    let mu_r = 0.41;
    out.push(relative_case(
        "mesh: rolling sphere: angular deceleration (5/7) mu_r g / R",
        rolling_deceleration_on(
            engine,
            RollingModel::ConstantDirectionalTorque,
            mu_r,
            Floor::MeshPlate,
        ),
        5.0 / 7.0 * mu_r * 9.81 / R,
        0.02,
        "rad/s^2, CDT torque mu_r F_n R_i",
    ));
    out
}

/// A compliant mesh (`geometry.meshes[k].yield_force`): a sphere of weight W let go on a
/// plate that yields at F rests at Hertz's overlap for W where F > W, and where F < W
/// sinks into it at g (1 - F / W) (the elastic force stays at F; no damping, e = 1).
fn yielding_cases(engine: Engine<'_>) -> Vec<Case> {
    let m = mats();
    let g = 9.81f64;
    let tpl = sphere_template(R, m.seed.density, 64);
    let weight = tpl.mass * g;
    let sphere_on = |e: f64, yield_force: f64| {
        let pw = pair(&m.seed, &m.al, e, 0.5, 0.0);
        let mut w = World::new(
            Vec3::new(0.0, 0.0, -g as f32),
            m.step(R) as f32,
            pw,
            pw,
            options(false),
        );
        Floor::MeshPlateYielding {
            yield_force: yield_force as f32,
        }
        .install(&mut w);
        let t = w.add_template(tpl.clone());
        // Touching the plate on a face, at rest.
        w.add_body(
            t,
            Vec3::new(0.003, 0.006, R as f32),
            Quat::IDENTITY,
            Vec3::ZERO,
            Vec3::ZERO,
        );
        (Stepper::new(engine, w), f64::from(pw.e_star))
    };
    let hertz = |f: f64, e_star: f64| (3.0 * f / (4.0 * e_star * R.sqrt())).powf(2.0 / 3.0);
    let mut out = Vec::new();
    // Holding: F = 2 W, damped (e = 0.2) to rest.
    let (mut s, e_star) = sphere_on(0.2, 2.0 * weight);
    s.run_until(0.05);
    let rest = R - f64::from(s.world().bodies[0].pos.z);
    out.push(relative_case(
        "mesh yielding at 2 W: a sphere rests at Hertz's overlap for W, (3 W / (4 E* sqrt R))^(2/3)",
        rest,
        hertz(weight, e_star),
        0.01,
        "m (an ulp of the centre's height is 2e-4 of the overlap)",
    ));
    // Sinking: F = W / 2, undamped; timed once the overlap is well past the yield's.
    let (mut s, e_star) = sphere_on(1.0, 0.5 * weight);
    let past = 2.0 * hertz(0.5 * weight, e_star);
    // (Bounded: a plate that holds the sphere never lets it past; the case then fails.)
    while R - f64::from(s.world().bodies[0].pos.z) < past && s.world().time < 0.01 {
        s.steps(1);
    }
    let (v1, t1) = (f64::from(s.world().bodies[0].vel.z), s.world().time);
    s.run_until(t1 + 0.015);
    let w = s.world();
    out.push(relative_case(
        "mesh yielding at W / 2: a sphere sinks into it at g (1 - F / W)",
        -(f64::from(w.bodies[0].vel.z) - v1) / (w.time - t1),
        g * 0.5,
        0.005,
        "m/s^2 (f32 velocity sums over ~500 steps)",
    ));
    out
}
