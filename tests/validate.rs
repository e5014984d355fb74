//! The analytic cases of `gpudem validate`, one test each (see src/validate.rs for the
//! closed forms and the reason for every tolerance).

mod common;

use gpudem::validate::{self, Case, Engine};

fn check(cases: &[Case]) {
    for c in cases {
        eprintln!(
            "{}: measured {:.6e}, expected {:.6e}, tolerance {:.3e} ({})",
            c.name, c.measured, c.expected, c.tolerance, c.detail
        );
    }
    let failed: Vec<&Case> = cases.iter().filter(|c| !c.pass).collect();
    assert!(failed.is_empty(), "{failed:#?}");
}

#[test]
fn mesh_walls_repeat_the_plate_cases_on_faces_edges_and_corners() {
    check(&validate::mesh_cases());
}

/// The same mesh cases on the WGSL pipeline (`shaders/shared/mesh.wgsl`), to the same
/// closed forms and tolerances: a contact counted twice on an edge or a vertex shortens
/// the impact by 24 %, a lost one lets the sphere through.
#[test]
fn mesh_walls_repeat_the_plate_cases_on_the_gpu_pipeline() {
    check_on_gpu(
        "mesh_walls_repeat_the_plate_cases_on_the_gpu_pipeline",
        validate::mesh_cases_on,
    );
}

/// `cases` on the WGSL pipeline of the software (or any) adapter, checked as on the CPU;
/// skipped without an adapter outside CI.
fn check_on_gpu(test: &str, cases: impl FnOnce(Engine<'_>) -> Vec<Case>) {
    let Some(ctx) = common::gpu_or_skip(test) else {
        return;
    };
    let pipes = gpudem::gpu::dem::DemPipelines::new(&ctx).expect("pipelines");
    check(&cases(Engine::Gpu(&ctx, &pipes)));
}

#[test]
fn restitution_on_the_plate_matches_input_and_clamping_raises_it() {
    check(&validate::restitution_cases());
}

#[test]
fn undamped_impact_lasts_the_hertz_contact_time() {
    check(&[validate::hertz_duration_case()]);
}

#[test]
fn head_on_impact_conserves_momentum_and_recovers_restitution() {
    check(&validate::head_on_cases());
}

#[test]
fn cohesive_spheres_settle_at_the_closed_form_overlap() {
    check(&[validate::cohesion_case()]);
}

#[test]
fn clump_sticks_below_the_friction_angle_and_slides_at_g_sin_minus_mu_cos_above() {
    check(&validate::incline_cases());
}

#[test]
fn rolling_sphere_decelerates_at_the_constant_torque_rate() {
    check(&[validate::rolling_case()]);
}

#[test]
fn epsd_rolling_law() {
    check(&validate::epsd_rolling_cases());
}

/// The EPSD rolling dashpot (type C): two spheres rolling on each other ring down at the
/// closed-form damping ratio and period; without the dashpot they do not damp.
#[test]
fn epsd_rolling_dashpot_rings_down_at_the_closed_form_ratio() {
    check(&validate::epsd_dashpot_cases());
}

/// The same ring-down on the WGSL pipeline (`shaders/shared/contact.wgsl`), to the same
/// closed forms and tolerances.
#[test]
fn epsd_rolling_dashpot_rings_down_on_the_gpu_pipeline() {
    check_on_gpu(
        "epsd_rolling_dashpot_rings_down_on_the_gpu_pipeline",
        validate::epsd_dashpot_cases_on,
    );
}

#[test]
fn torque_free_clump_conserves_energy_and_momentum_and_flips_about_the_intermediate_axis() {
    check(&validate::free_rotation_cases());
}

#[test]
fn template_mass_properties_match_closed_forms() {
    check(&validate::template_cases());
}

#[test]
fn five_hundred_poured_clumps_settle_without_explosion_or_escape() {
    let (cases, stats) = validate::pour_cases(500, 0.4);
    eprintln!("{stats:?}");
    assert_eq!(stats.placed, 500, "the factory must place every clump here");
    check(&cases);
}

#[test]
fn a_too_large_time_step_stops_with_step_body_and_cause() {
    use gpudem::physics::contact::{LawOptions, PairParams};
    use gpudem::scene::template::sphere_template;
    use gpudem::state::{Wall, World};
    let cfg = gpudem::config::Config::embedded_default();
    let s = cfg.scene();
    let pw = PairParams::new(
        &s.materials.seed,
        &s.materials.aluminium,
        &s.interactions.seed_aluminium,
        true,
    );
    let opt = LawOptions {
        rolling_model: gpudem::config::RollingModel::ConstantDirectionalTorque,
        rolling_radius: gpudem::config::RollingRadius::ContactDistance,
        rolling_torsion: true,
        clamp_attractive: false,
        tangential_limit: gpudem::config::TangentialLimit::SpringAndDamping,
        rolling_damping: 0.0,
    };
    let mut w = World::new(glam::Vec3::new(0.0, 0.0, -9.81), 2e-3, pw, pw, opt);
    w.walls.push(Wall::Plane {
        point: glam::Vec3::ZERO,
        normal: glam::Vec3::Z,
    });
    let t = w.add_template(sphere_template(0.002, 878.0, 32));
    // Start deep inside the plate: the first step's Hertz force at dt = 2 ms launches it.
    w.add_body(
        t,
        glam::Vec3::new(0.0, 0.0, 0.0005),
        glam::Quat::IDENTITY,
        glam::Vec3::ZERO,
        glam::Vec3::ZERO,
    );
    let mut err = None;
    for _ in 0..100 {
        if let Err(e) = w.step() {
            err = Some(e.to_string());
            break;
        }
    }
    let msg = err.expect("the run must stop");
    assert!(
        msg.contains("step 1") && msg.contains("body 0") && msg.contains("time step too large"),
        "{msg}"
    );
}
