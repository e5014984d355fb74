//! A contact that slides from one triangle of a mesh onto its neighbour keeps its
//! tangential spring (`state::mesh::spring_source`, and the same rule in
//! `shaders/dem_forces.wgsl`), on both engines: a sphere resting on a flat plate of two
//! triangles that share the edge x = 0 is carried across the edge at 1 mm/s (its velocity
//! set before every step, so the spring accumulates 1 mm/s x dt per step up to the
//! Coulomb limit, 2.1e-7 m, in about 20 steps). The contact is on the edge (taken by
//! triangle 0, the lower number) while its centre is within the feature snap of it (1e-5
//! of the 40 mm edge: 0.4 um), then on triangle 1's face. A spring that restarted there
//! would drop from the limit to one step's worth (1e-8 m).

mod common;

use glam::{Quat, Vec3};
use gpudem::state::{MESH_KEY, MeshMotion, MeshWall, World};

const V: f32 = 1e-3;

fn world() -> World {
    let c = gpudem::config::Config::embedded_default();
    let s = c.scene();
    let pair = gpudem::physics::contact::PairParams::new(
        &s.materials.seed,
        &s.materials.aluminium,
        &s.interactions.seed_aluminium,
        false,
    );
    let opt = gpudem::physics::contact::LawOptions {
        rolling_model: gpudem::config::RollingModel::ConstantDirectionalTorque,
        rolling_radius: gpudem::config::RollingRadius::ContactDistance,
        rolling_torsion: true,
        clamp_attractive: false,
        tangential_limit: gpudem::config::TangentialLimit::SpringAndDamping,
        rolling_damping: 0.0,
    };
    let mut w = World::new(Vec3::new(0.0, 0.0, -9.81), 1e-5, pair, pair, opt);
    let tris = [
        [[-0.02, 0.0, 0.0], [0.0, -0.02, 0.0], [0.0, 0.02, 0.0]],
        [[0.0, -0.02, 0.0], [0.02, 0.0, 0.0], [0.0, 0.02, 0.0]],
    ];
    let mesh = gpudem::scene::stl::parse(
        &gpudem::scene::stl::write(&tris, true),
        "two",
        gpudem::scene::stl::Units::Metre,
        &Default::default(),
    )
    .unwrap();
    w.meshes
        .push(MeshWall::new("two", mesh, MeshMotion::Fixed, 0.01));
    let r = 0.002f32;
    let t = w.add_template(gpudem::scene::template::sphere_template(
        f64::from(r),
        s.materials.seed.density,
        16,
    ));
    // 50 steps before the edge (0.1 um before its snap zone), at about the static overlap.
    w.add_body(
        t,
        Vec3::new(-50.5 * V * 1e-5, 0.0, r - 1.0e-6),
        Quat::IDENTITY,
        Vec3::ZERO,
        Vec3::ZERO,
    );
    w
}

/// The (triangle, length in m) of the sphere's mesh spring.
fn springs(history: &[((u32, u32), Vec3)]) -> Option<(u32, f32)> {
    history
        .iter()
        .find(|(k, _)| k.1 >= MESH_KEY)
        .map(|(k, v)| (k.1 - MESH_KEY, v.length()))
}

fn check(trace: &[Option<(u32, f32)>], engine: &str) {
    eprintln!("{engine}: {trace:?}");
    let first = trace
        .iter()
        .position(|s| s.is_some_and(|s| s.0 == 1))
        .unwrap_or_else(|| panic!("{engine}: the contact never reached triangle 1"));
    assert!(first > 5, "{engine}: on triangle 1 from the start");
    let before = trace[first - 1].expect("a spring before the crossing");
    let after = trace[first].unwrap();
    assert_eq!(before.0, 0, "{engine}");
    // Before: at the limit; after: carried on (not one step's worth).
    assert!(
        after.1 > 0.9 * before.1 && before.1 > 10.0 * V * 1e-5,
        "{engine}: the spring went from {:.3e} m on triangle 0 to {:.3e} m on triangle 1",
        before.1,
        after.1
    );
}

#[test]
fn a_contact_sliding_onto_the_next_triangle_keeps_its_spring_on_both_engines() {
    let step = |w: &mut World| {
        w.bodies[0].vel = Vec3::new(V, 0.0, 0.0);
        w.bodies[0].w_body = Vec3::ZERO;
    };
    let mut cpu = world();
    let mut trace = Vec::new();
    for _ in 0..120 {
        step(&mut cpu);
        cpu.step().unwrap();
        let h: Vec<_> = cpu
            .history
            .iter()
            .filter(|(_, v)| !v.is_zero())
            .map(|(k, v)| (*k, v.tangential))
            .collect();
        trace.push(springs(&h));
    }
    check(&trace, "cpu");
    let Some(ctx) =
        common::gpu_or_skip("a_contact_sliding_onto_the_next_triangle_keeps_its_spring")
    else {
        return;
    };
    let pipes = gpudem::gpu::dem::DemPipelines::new(&ctx).unwrap();
    let w = world();
    let cap = gpudem::gpu::dem::Capacity {
        clumps: 1,
        spheres: 1,
    };
    let mut b =
        gpudem::gpu::dem::DemBatch::new(&ctx, &pipes, vec![w], &[cap], 0.002, 0.0016).unwrap();
    let mut trace = Vec::new();
    for _ in 0..120 {
        step(&mut b.worlds[0]);
        b.advance(1).unwrap();
        let h: Vec<_> = b
            .read_history(0)
            .into_iter()
            .map(|(k, v)| (k, v.tangential))
            .collect();
        trace.push(springs(&h));
    }
    check(&trace, "gpu");
}
