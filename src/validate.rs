//! `gpudem validate`: analytic cases for the CPU reference, each printing measured vs
//! expected with its tolerance. Every case is also a test in `tests/validate.rs`.
//!
//! Materials are the paper's seed (G = 1.66 MPa, nu = 0.31, 878 kg/m^3) and aluminium. Time
//! steps of the impact cases resolve the Hertz contact (dt = t_c / 200): the 20 % Rayleigh
//! step of the 2 mm sphere (3.1e-5 s) gives only ~10 steps in its 1 m/s impact (t_c =
//! 3.25e-4 s, case 2), too coarse to test a 1 % restitution tolerance.

use crate::config::{Config, PairCoefficients, RollingModel, RollingRadius};
use crate::physics::contact::{LawOptions, PairParams};
use crate::physics::time_scales::{hertz_contact_time, rayleigh_time};
use crate::scene::factory::{Factory, Region, SizeSampler};
use crate::scene::template::{custom_template, seed_template, sphere_template};
use crate::state::{Wall, World};
use glam::{Quat, Vec3};
use serde::Serialize;

mod mesh;
mod pour;
pub use mesh::{mesh_cases, mesh_cases_on};
pub use pour::{PourStats, SETTLED_KE_PER_CLUMP, pour, pour_cases};

/// One case.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    /// Name.
    pub name: String,
    /// Measured value.
    pub measured: f64,
    /// Expected value (closed form).
    pub expected: f64,
    /// Allowed |measured - expected| (absolute, in the case's unit).
    pub tolerance: f64,
    /// Pass.
    pub pass: bool,
    /// Unit and what the tolerance means.
    pub detail: String,
}

fn case(name: &str, measured: f64, expected: f64, tolerance: f64, detail: &str) -> Case {
    Case {
        name: name.into(),
        measured,
        expected,
        tolerance,
        pass: measured.is_finite() && (measured - expected).abs() <= tolerance,
        detail: detail.into(),
    }
}

fn relative_case(name: &str, measured: f64, expected: f64, rel: f64, unit: &str) -> Case {
    case(
        name,
        measured,
        expected,
        rel * expected.abs(),
        &format!("{unit}; tolerance {} % of expected", rel * 100.0),
    )
}

struct Mats {
    seed: crate::config::Material,
    al: crate::config::Material,
}

fn mats() -> Mats {
    let c = Config::embedded_default();
    Mats {
        seed: c.scene().materials.seed,
        al: c.scene().materials.aluminium,
    }
}

fn pair(
    m1: &crate::config::Material,
    m2: &crate::config::Material,
    e: f64,
    mu_s: f64,
    mu_r: f64,
) -> PairParams {
    PairParams::new(
        m1,
        m2,
        &PairCoefficients {
            restitution: e,
            static_friction: mu_s,
            rolling_friction: mu_r,
        },
        mu_r > 0.0,
    )
}

fn options(clamp: bool) -> LawOptions {
    LawOptions {
        rolling_model: RollingModel::ConstantDirectionalTorque,
        rolling_radius: RollingRadius::ContactDistance,
        rolling_torsion: true,
        clamp_attractive: clamp,
        tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
    }
}

const R: f64 = 0.002;

/// The engine a case steps its world on: the CPU reference, or the WGSL pipeline on a GPU
/// adapter (the mesh cases run on both).
#[derive(Clone, Copy)]
pub enum Engine<'a> {
    /// The CPU reference.
    Cpu,
    /// The GPU pipeline on this adapter.
    Gpu(
        &'a crate::gpu::GpuContext,
        &'a crate::gpu::dem::DemPipelines,
    ),
}

/// A case's world on its engine.
enum Stepper<'a> {
    Cpu(Box<World>),
    Gpu(Box<crate::gpu::dem::DemBatch<'a>>),
}

impl<'a> Stepper<'a> {
    fn new(engine: Engine<'a>, w: World) -> Stepper<'a> {
        match engine {
            Engine::Cpu => Stepper::Cpu(Box::new(w)),
            Engine::Gpu(ctx, pipes) => {
                let max_r = crate::gpu::dem::max_radius(&w);
                let cap = crate::gpu::dem::Capacity {
                    clumps: w.bodies.len(),
                    spheres: w.sphere_count(),
                };
                let skin = crate::run::SKIN_FRACTION * max_r;
                Stepper::Gpu(Box::new(
                    crate::gpu::dem::DemBatch::new(ctx, pipes, vec![w], &[cap], max_r, skin)
                        .expect("a one-world GPU batch"),
                ))
            }
        }
    }

    fn world(&mut self) -> &mut World {
        match self {
            Stepper::Cpu(w) => w,
            Stepper::Gpu(b) => &mut b.worlds[0],
        }
    }

    /// Advance `n` steps.
    fn steps(&mut self, n: u32) {
        match self {
            Stepper::Cpu(w) => {
                for _ in 0..n {
                    w.step().expect("stable");
                }
            }
            Stepper::Gpu(b) => b.advance(n).expect("stable"),
        }
    }

    /// Step until the world's time reaches `t`, s (the CPU reference one step at a time,
    /// the GPU in chunks of up to 100 steps that stop on the first step at or past `t`).
    fn run_until(&mut self, t: f64) {
        while self.world().time < t {
            let n = match self {
                Stepper::Cpu(_) => 1,
                Stepper::Gpu(b) => {
                    let w = &b.worlds[0];
                    (((t - w.time) / f64::from(w.dt)).floor() as u32).clamp(1, 100)
                }
            };
            self.steps(n);
        }
    }

    /// Contacts in the last step.
    fn contacts(&mut self) -> usize {
        match self {
            Stepper::Cpu(w) => w.contacts,
            Stepper::Gpu(b) => b.read_loads(0).contacts,
        }
    }
}

/// What the plate cases stand on: the analytic plane z = 0, or a mesh (`validate::mesh`).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Floor {
    /// `Wall::Plane` z = 0.
    Plane,
    /// A triangulated plate in z = 0 ([`mesh::plate`]).
    MeshPlate,
    /// A triangulated cube below z = 0 and y = 0 (and x = 0), for edge and corner impacts.
    MeshBox,
    /// [`Floor::MeshPlate`] of a material of its own: the world's seed-wall pair but the
    /// static friction `mu_s` (restitution 0.2, no rolling friction).
    MeshPlateOf {
        /// Its static friction coefficient.
        mu_s: f64,
    },
}

impl Floor {
    fn install(self, w: &mut World) {
        match self {
            Floor::Plane => w.walls.push(Wall::Plane {
                point: Vec3::ZERO,
                normal: Vec3::Z,
            }),
            Floor::MeshPlate => w.meshes.push(crate::state::MeshWall::new(
                "plate",
                mesh::plate(),
                crate::state::MeshMotion::Fixed,
                0.01,
            )),
            Floor::MeshBox => w.meshes.push(crate::state::MeshWall::new(
                "box",
                mesh::cube_below_origin(),
                crate::state::MeshMotion::Fixed,
                0.01,
            )),
            Floor::MeshPlateOf { mu_s } => {
                let m = mats();
                let mut plate = crate::state::MeshWall::new(
                    "plate",
                    mesh::plate(),
                    crate::state::MeshMotion::Fixed,
                    0.01,
                );
                plate.pair = Some(pair(&m.seed, &m.al, 0.2, mu_s, 0.0));
                w.meshes.push(plate);
            }
        }
    }
}

/// Sphere on the plate at `v0`, no gravity: rebound / impact speed and contact duration.
fn plate_impact(e: f64, clamp: bool, v0: f32) -> (f64, f64) {
    impact(
        Engine::Cpu,
        e,
        clamp,
        v0,
        Floor::Plane,
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::Z,
    )
}

/// A sphere of radius R sent at `v0` along -`away` (unit) onto `floor` at `spot`, no
/// gravity, from R + 1 um away: the rebound speed along `away` / `v0`, and the contact
/// duration, s.
fn impact(
    engine: Engine<'_>,
    e: f64,
    clamp: bool,
    v0: f32,
    floor: Floor,
    spot: Vec3,
    away: Vec3,
) -> (f64, f64) {
    let m = mats();
    let tpl = sphere_template(R, m.seed.density, 64);
    let pw = pair(&m.seed, &m.al, e, 0.5, 0.0);
    let tc = hertz_contact_time(tpl.mass, R, f64::from(pw.e_star), f64::from(v0));
    let mut w = World::new(Vec3::ZERO, (tc / 200.0) as f32, pw, pw, options(clamp));
    floor.install(&mut w);
    let t = w.add_template(tpl);
    w.add_body(
        t,
        spot + away * (R as f32 + 1e-6),
        Quat::IDENTITY,
        -away * v0,
        Vec3::ZERO,
    );
    let mut s = Stepper::new(engine, w);
    let (mut in_contact, mut steps_in_contact, mut touched) = (false, 0u64, false);
    for _ in 0..100_000 {
        s.steps(1);
        in_contact = s.contacts() > 0;
        if in_contact {
            touched = true;
            steps_in_contact += 1;
        }
        if touched && !in_contact {
            break;
        }
    }
    assert!(!in_contact, "contact did not end");
    let w = s.world();
    (
        f64::from(w.bodies[0].vel.dot(away) / v0),
        steps_in_contact as f64 * f64::from(w.dt),
    )
}

/// Case 1: restitution on the plate (EDEM's damping, and the clamped variant).
pub fn restitution_cases() -> Vec<Case> {
    let mut out: Vec<Case> = [0.2, 0.346, 0.6]
        .iter()
        .map(|&e| {
            relative_case(
                &format!("plate rebound/impact speed, e = {e}"),
                plate_impact(e, false, 1.0).0,
                e,
                0.01,
                "ratio",
            )
        })
        .collect();
    // Clamping the attractive end of the damped force lets the sphere leave earlier and
    // faster: it must come out above the input e (about 0.43 for 0.346 was measured with
    // another code); this case only requires it to exceed the input by more than 5 %.
    let clamped = plate_impact(0.346, true, 1.0).0;
    out.push(Case {
        name: "clamped normal force raises the effective restitution (e = 0.346)".into(),
        measured: clamped,
        expected: 0.346,
        tolerance: f64::INFINITY,
        pass: clamped > 0.346 * 1.05,
        detail: "pass when measured > 1.05 x input".into(),
    });
    out
}

/// Case 2: undamped Hertz impact duration.
pub fn hertz_duration_case() -> Case {
    let m = mats();
    let tpl = sphere_template(R, m.seed.density, 64);
    let pw = pair(&m.seed, &m.al, 1.0, 0.5, 0.0);
    let expected = hertz_contact_time(tpl.mass, R, f64::from(pw.e_star), 1.0);
    let (ratio, measured) = plate_impact(1.0, false, 1.0);
    let mut c = relative_case(
        "undamped Hertz contact duration (s)",
        measured,
        expected,
        0.02,
        "s, Johnson (1985) t_c = 2.868 (m*^2/(R* E*^2 v0))^(1/5)",
    );
    c.detail.push_str(&format!("; rebound ratio {ratio:.5}"));
    c
}

/// Case 3: head-on sphere-sphere impact: momentum and restitution.
pub fn head_on_cases() -> Vec<Case> {
    let m = mats();
    let e = 0.346;
    let pp = pair(&m.seed, &m.seed, e, 0.5, 0.0);
    let (r1, r2) = (0.002, 0.0015);
    let t1 = sphere_template(r1, m.seed.density, 64);
    let t2 = sphere_template(r2, m.seed.density, 64);
    let m_eff = t1.mass * t2.mass / (t1.mass + t2.mass);
    let tc = hertz_contact_time(m_eff, r1 * r2 / (r1 + r2), f64::from(pp.e_star), 1.0);
    let mut w = World::new(Vec3::ZERO, (tc / 200.0) as f32, pp, pp, options(false));
    let a = w.add_template(t1);
    let b = w.add_template(t2);
    let gap = 1e-6;
    w.add_body(
        a,
        Vec3::new(-(r1 as f32) - gap, 0.0, 0.0),
        Quat::IDENTITY,
        Vec3::new(0.5, 0.0, 0.0),
        Vec3::ZERO,
    );
    w.add_body(
        b,
        Vec3::new(r2 as f32 + gap, 0.0, 0.0),
        Quat::IDENTITY,
        Vec3::new(-0.5, 0.0, 0.0),
        Vec3::ZERO,
    );
    let p = |w: &World| {
        w.bodies
            .iter()
            .map(|b| f64::from(b.mass) * f64::from(b.vel.x))
            .sum::<f64>()
    };
    let scale: f64 = w
        .bodies
        .iter()
        .map(|b| f64::from(b.mass) * f64::from(b.vel.x).abs())
        .sum();
    let p0 = p(&w);
    let mut touched = false;
    for _ in 0..100_000 {
        w.step().expect("stable");
        touched |= w.contacts > 0;
        if touched && w.contacts == 0 {
            break;
        }
    }
    let e_out = f64::from((w.bodies[1].vel.x - w.bodies[0].vel.x) / 1.0);
    vec![
        case(
            "head-on impact: momentum change / sum |m v|",
            (p(&w) - p0).abs() / scale,
            0.0,
            1e-6,
            "relative; equal and opposite contact forces, f32 rounding only",
        ),
        relative_case(
            "head-on impact: restitution recovered",
            e_out,
            e,
            0.01,
            "ratio",
        ),
    ]
}

/// Cohesion (simplified JKR, F_c = k pi R* delta): two equal spheres in zero gravity,
/// touching with a small overlap and at rest, are pulled together and settle (damped) where
/// the Hertz force balances the attraction: 4/3 E* sqrt(R*) delta^(3/2) = k pi R* delta, so
/// delta_eq = (3 pi k sqrt(R*) / (4 E*))^2.
pub fn cohesion_case() -> Case {
    let m = mats();
    let k = 1.0e5;
    let pp = pair(&m.seed, &m.seed, 0.3, 0.5, 0.0).with_cohesion(k);
    let r = R;
    let r_eff = r / 2.0;
    let want =
        (3.0 * std::f64::consts::PI * k * r_eff.sqrt() / (4.0 * f64::from(pp.e_star))).powi(2);
    let tpl = sphere_template(r, m.seed.density, 64);
    let m_eff = tpl.mass / 2.0;
    let tc = hertz_contact_time(m_eff, r_eff, f64::from(pp.e_star), 0.01);
    let mut w = World::new(Vec3::ZERO, (tc / 100.0) as f32, pp, pp, options(false));
    let a = w.add_template(tpl.clone());
    let b = w.add_template(tpl);
    let x = (r - 0.25 * want) as f32; // overlap want / 2 to start
    w.add_body(
        a,
        Vec3::new(-x, 0.0, 0.0),
        Quat::IDENTITY,
        Vec3::ZERO,
        Vec3::ZERO,
    );
    w.add_body(
        b,
        Vec3::new(x, 0.0, 0.0),
        Quat::IDENTITY,
        Vec3::ZERO,
        Vec3::ZERO,
    );
    for _ in 0..20_000 {
        w.step().expect("stable");
    }
    let overlap = 2.0 * r - f64::from(w.bodies[1].pos.x - w.bodies[0].pos.x);
    relative_case(
        "cohesion: equilibrium overlap of two spheres = (3 pi k sqrt(R*) / 4 E*)^2 (k = 1e5 J/m^3)",
        overlap,
        want,
        0.002,
        "m (f32 positions of 2e-3 m resolve 2.4e-10 m = 2.5e-5 of the overlap; the rest is what 20 000 steps leave of the damped oscillation)",
    )
}

/// A 5-sphere seed of mean size lying flat on `floor`, settled.
fn settled_seed_on<'a>(engine: Engine<'a>, mu_s: f64, mu_r: f64, floor: Floor) -> Stepper<'a> {
    let m = mats();
    let tpl = seed_template(5.90e-3, 4.69e-3, 3.26e-3, 5, m.seed.density, 64).expect("template");
    let pw = pair(&m.seed, &m.al, 0.2, mu_s, mu_r);
    let rmin = tpl
        .elements
        .iter()
        .map(|e| e.radius)
        .fold(f32::INFINITY, f32::min);
    let dt = 0.2
        * rayleigh_time(
            f64::from(rmin),
            m.seed.density,
            m.seed.shear_modulus,
            m.seed.poisson_ratio,
        );
    let mut w = World::new(
        Vec3::new(0.0, 0.0, -9.81),
        dt as f32,
        pw,
        pw,
        options(false),
    );
    floor.install(&mut w);
    let half_t = 3.26e-3 / 2.0;
    let t = w.add_template(tpl);
    w.add_body(
        t,
        Vec3::new(0.0, 0.0, half_t),
        Quat::IDENTITY,
        Vec3::ZERO,
        Vec3::ZERO,
    );
    let mut s = Stepper::new(engine, w);
    s.run_until(0.05);
    s
}

/// Tilt `w`'s gravity (9.81 m/s^2) by `deg` about y and run it for 0.1 s; returns the
/// first body's speed along x at 30 ms and that time (the incline cases' start of the
/// acceleration window).
fn tilt_and_run(s: &mut Stepper<'_>, deg: f64) -> (f64, f64) {
    let (g, a) = (9.81f64, deg.to_radians());
    let w = s.world();
    w.gravity = Vec3::new((g * a.sin()) as f32, 0.0, (-g * a.cos()) as f32);
    let t0 = w.time;
    s.run_until(t0 + 0.03);
    let w = s.world();
    let (v1, t1) = (f64::from(w.bodies[0].vel.x), w.time);
    s.run_until(t0 + 0.1);
    (v1, t1)
}

/// Case 4: clump on an inclined plate (gravity tilted by the angle), rolling friction off.
pub fn incline_cases() -> Vec<Case> {
    incline_cases_on(Engine::Cpu, Floor::Plane, "")
}

/// [`incline_cases`] on `floor`, the names prefixed with `prefix`.
fn incline_cases_on(engine: Engine<'_>, floor: Floor, prefix: &str) -> Vec<Case> {
    let mu = 0.55;
    let g = 9.81f64;
    let run = |deg: f64| {
        let mut s = settled_seed_on(engine, mu, 0.0, floor);
        let (v1, t1) = tilt_and_run(&mut s, deg);
        let w = s.world();
        (
            f64::from(w.bodies[0].vel.x),
            v1,
            t1,
            w.time,
            f64::from(w.bodies[0].pos.x),
        )
    };
    let (v_stick, _, _, _, x_stick) = run(20.0);
    let (v2, v1, t1, t2, _) = run(40.0);
    let a_meas = (v2 - v1) / (t2 - t1);
    let a_exp = g * (40f64.to_radians().sin() - mu * 40f64.to_radians().cos());
    vec![
        case(
            &format!("{prefix}incline 20 deg (tan < mu = 0.55): speed after 0.1 s (m/s)"),
            v_stick.abs(),
            0.0,
            1e-4,
            &format!("m/s, sticks; displacement {x_stick:.2e} m (tangential spring)"),
        ),
        relative_case(
            &format!("{prefix}incline 40 deg: sliding acceleration g (sin a - mu cos a)"),
            a_meas,
            a_exp,
            0.01,
            "m/s^2",
        ),
    ]
}

/// A sphere of radius R resting on the plate under the rolling law `model` (seed-aluminium
/// friction 0.55, rolling friction `mu_r`), started at the static Hertz overlap and
/// settled for 0.01 s.
fn sphere_on_plate(model: RollingModel, mu_r: f64) -> Stepper<'static> {
    sphere_on(Engine::Cpu, model, mu_r, Floor::Plane)
}

/// [`sphere_on_plate`] on `floor`.
fn sphere_on<'a>(engine: Engine<'a>, model: RollingModel, mu_r: f64, floor: Floor) -> Stepper<'a> {
    let m = mats();
    let tpl = sphere_template(R, m.seed.density, 64);
    let pw = pair(&m.seed, &m.al, 0.2, 0.55, mu_r);
    let dt = 0.2
        * rayleigh_time(
            R,
            m.seed.density,
            m.seed.shear_modulus,
            m.seed.poisson_ratio,
        );
    let mut w = World::new(
        Vec3::new(0.0, 0.0, -9.81),
        dt as f32,
        pw,
        pw,
        LawOptions {
            rolling_model: model,
            ..options(false)
        },
    );
    floor.install(&mut w);
    // Start at the static Hertz overlap delta = (3 m g / (4 E* sqrt(R)))^(2/3).
    let delta = (3.0 * tpl.mass * 9.81 / (4.0 * f64::from(pw.e_star) * R.sqrt())).powf(2.0 / 3.0);
    let t = w.add_template(tpl);
    w.add_body(
        t,
        Vec3::new(0.0, 0.0, (R - delta) as f32),
        Quat::IDENTITY,
        Vec3::ZERO,
        Vec3::ZERO,
    );
    let mut s = Stepper::new(engine, w);
    s.run_until(0.01);
    s
}

/// The angular deceleration (rad/s^2) of a sphere set rolling at 0.1 m/s on the plate
/// under `model`, measured from 5 to 20 ms after the start.
fn rolling_deceleration(model: RollingModel, mu_r: f64) -> f64 {
    rolling_deceleration_on(Engine::Cpu, model, mu_r, Floor::Plane)
}

/// [`rolling_deceleration`] on `floor`.
fn rolling_deceleration_on(
    engine: Engine<'_>,
    model: RollingModel,
    mu_r: f64,
    floor: Floor,
) -> f64 {
    let mut s = sphere_on(engine, model, mu_r, floor);
    let w = s.world();
    let v0 = 0.1f32;
    w.bodies[0].vel = Vec3::new(v0, 0.0, 0.0);
    w.bodies[0].w_body = w.bodies[0].q.inverse() * Vec3::new(0.0, v0 / R as f32, 0.0);
    let t0 = w.time;
    s.run_until(t0 + 0.005);
    let w = s.world();
    let (w1, t1) = (f64::from(w.bodies[0].w_world().y), w.time);
    s.run_until(t0 + 0.02);
    let w = s.world();
    (w1 - f64::from(w.bodies[0].w_world().y)) / (w.time - t1)
}

/// Case 5: a sphere rolling on the plate decelerates at (5/7) mu_r g / R (rad/s^2).
pub fn rolling_case() -> Case {
    let mu_r = 0.41;
    relative_case(
        "rolling sphere: angular deceleration (5/7) mu_r g / R",
        rolling_deceleration(RollingModel::ConstantDirectionalTorque, mu_r),
        5.0 / 7.0 * mu_r * 9.81 / R,
        0.02,
        "rad/s^2, CDT torque mu_r F_n R_i",
    )
}

/// Case 5b: the elastic-plastic spring-dashpot rolling law (EPSD). A rolling sphere
/// mobilises the spring fully, so it decelerates as under CDT; on an incline it rolls
/// down at (5/7) g (sin a - mu_r cos a) where tan a > mu_r (30 deg, mu_r = 0.41) and
/// stands where tan a < mu_r (15 deg), with its spin at rest far below the CDT's
/// per-step reversal mu_r F_n R dt / I (the CDT torque flips with the sign of the spin
/// at every step; a spring at rest holds a steady torque).
pub fn epsd_rolling_cases() -> Vec<Case> {
    let mu_r = 0.41;
    let g = 9.81f64;
    let epsd = RollingModel::ElasticPlasticSpringDashpot;
    // Gravity tilted by `deg`; returns (speed at 30 ms, its time, speed and angular speed
    // at 100 ms, that time, dt).
    let incline = |model: RollingModel, deg: f64| {
        let mut s = sphere_on_plate(model, mu_r);
        let (v1, t1) = tilt_and_run(&mut s, deg);
        let w = s.world();
        let b = &w.bodies[0];
        (
            v1,
            t1,
            f64::from(b.vel.x),
            f64::from(b.w_world().length()),
            w.time,
            f64::from(w.dt),
        )
    };
    let (v1, t1, v2, _, t2, _) = incline(epsd, 30.0);
    let a30 = 30f64.to_radians();
    let a_exp = 5.0 / 7.0 * g * (a30.sin() - mu_r * a30.cos());
    let (_, _, v_hold, w_hold, _, dt) = incline(epsd, 15.0);
    let (_, _, _, w_cdt, _, _) = incline(RollingModel::ConstantDirectionalTorque, 15.0);
    // The CDT's per-step change of spin at rest: mu_r m g cos a R dt / (2/5 m R^2).
    let a15 = 15f64.to_radians();
    let reversal = mu_r * g * a15.cos() * dt / (0.4 * R);
    vec![
        relative_case(
            "EPSD rolling sphere: angular deceleration (5/7) mu_r g / R",
            rolling_deceleration(epsd, mu_r),
            5.0 / 7.0 * mu_r * 9.81 / R,
            0.02,
            "rad/s^2, the rolling spring at full mobilisation mu_r F_n R",
        ),
        relative_case(
            "EPSD sphere on a 30 deg incline (tan > mu_r = 0.41): rolls at (5/7) g (sin a - mu_r cos a)",
            (v2 - v1) / (t2 - t1),
            a_exp,
            0.02,
            "m/s^2",
        ),
        case(
            "EPSD sphere on a 15 deg incline (tan < mu_r): speed after 0.1 s (m/s)",
            v_hold.abs(),
            0.0,
            1e-4,
            "m/s, held by the rolling spring",
        ),
        case(
            "EPSD sphere held on the 15 deg incline: spin after 0.1 s against the CDT's per-step reversal mu_r g cos a dt / (0.4 R)",
            w_hold / reversal,
            0.0,
            0.05,
            &format!(
                "ratio; spin {w_hold:.2e} rad/s under EPSD, {w_cdt:.2e} rad/s under CDT, reversal {reversal:.2e} rad/s (a spring at rest holds its torque; 0.05: far below the CDT's chatter, which is of the order of the reversal)"
            ),
        ),
    ]
}

/// Case 6: torque-free asymmetric clump: energy and angular momentum; intermediate axis.
pub fn free_rotation_cases() -> Vec<Case> {
    let m = mats();
    let tpl = custom_template(
        &[
            ([0.0, 0.0, 0.0], 0.002),
            ([0.003, 0.0, 0.0], 0.0015),
            ([0.0, 0.002, 0.0005], 0.001),
        ],
        m.seed.density,
        64,
    );
    let inertia = tpl.inertia;
    let pp = pair(&m.seed, &m.seed, 0.5, 0.5, 0.0);
    let spin = |axis: usize, steps: u32| {
        let mut w = World::new(Vec3::ZERO, 1e-3, pp, pp, options(false));
        let t = w.add_template(tpl.clone());
        let mut w0 = Vec3::splat(1e-3 * 10.0);
        w0[axis] = 10.0;
        w.add_body(t, Vec3::ZERO, Quat::IDENTITY, Vec3::ZERO, w0);
        let l = |w: &World| {
            let b = &w.bodies[0];
            b.q * (b.inertia * b.w_body)
        };
        let (e0, l0) = (w.kinetic_energy(), l(&w));
        let mut min_ratio = 1.0f32;
        let mut max_de = 0.0f64;
        let mut max_dl = 0.0f64;
        for _ in 0..steps {
            w.step().expect("stable");
            min_ratio = min_ratio.min(w.bodies[0].w_body[axis] / 10.0);
            max_de = max_de.max((w.kinetic_energy() - e0).abs() / e0);
            max_dl = max_dl.max(f64::from((l(&w) - l0).length() / l0.length()));
        }
        (max_de, max_dl, min_ratio)
    };
    // (One run about the intermediate axis gives the conservation figures and the flip.)
    let (de, dl, flip) = spin(1, 10_000);
    let (_, _, stable_min) = spin(0, 10_000);
    let (_, _, stable_max) = spin(2, 10_000);
    vec![
        case(
            "free asymmetric clump: max relative kinetic energy change, 1e4 steps",
            de,
            0.0,
            1e-4,
            &format!(
                "relative; principal inertia {:.3e} {:.3e} {:.3e} kg m^2",
                inertia[0], inertia[1], inertia[2]
            ),
        ),
        case(
            "free asymmetric clump: max relative angular momentum change, 1e4 steps",
            dl,
            0.0,
            1e-4,
            "relative, world frame",
        ),
        Case {
            name: "spin about the intermediate axis flips (tennis-racket theorem)".into(),
            measured: f64::from(flip),
            expected: -1.0,
            tolerance: 0.2,
            pass: flip < -0.8,
            detail: "min of w_mid(t)/w_mid(0); unstable axis: reaches about -1".into(),
        },
        Case {
            name: "spin about the minor and major axes stays (stable axes)".into(),
            measured: f64::from(stable_min.min(stable_max)),
            expected: 1.0,
            tolerance: 0.01,
            pass: stable_min > 0.99 && stable_max > 0.99,
            detail: "min of w_axis(t)/w_axis(0) over both axes".into(),
        },
    ]
}

/// Case 8: template mass properties.
pub fn template_cases() -> Vec<Case> {
    let rho = 878.0;
    let s = sphere_template(R, rho, 64);
    let m_exp = 4.0 / 3.0 * std::f64::consts::PI * R.powi(3) * rho;
    let i_exp = 0.4 * m_exp * R * R;
    let seed = seed_template(5.90e-3, 4.69e-3, 3.26e-3, 5, rho, 64).expect("template");
    // Independent check of the seed union's volume: plain Monte Carlo with a fixed seed.
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(1);
    let (ext, n) = (
        [
            seed.extents[0] / 2.0,
            seed.extents[1] / 2.0,
            seed.extents[2] / 2.0,
        ],
        400_000,
    );
    let mut hit = 0u32;
    for _ in 0..n {
        let p = [
            rng.random_range(-ext[0]..ext[0]),
            rng.random_range(-ext[1]..ext[1]),
            rng.random_range(-ext[2]..ext[2]),
        ];
        if seed.elements.iter().any(|e| {
            (0..3)
                .map(|k| (p[k] - f64::from(e.offset[k])).powi(2))
                .sum::<f64>()
                <= f64::from(e.radius).powi(2)
        }) {
            hit += 1;
        }
    }
    let mc = f64::from(hit) / f64::from(n) * 8.0 * ext[0] * ext[1] * ext[2];
    vec![
        relative_case(
            "sphere template mass (kg)",
            s.mass,
            m_exp,
            0.005,
            "kg, 4/3 pi r^3 rho",
        ),
        relative_case(
            "sphere template moment of inertia (kg m^2)",
            s.inertia[0],
            i_exp,
            0.005,
            "kg m^2, 2/5 m r^2",
        ),
        relative_case(
            "5-sphere seed: union volume, voxel grid vs Monte Carlo (m^3)",
            seed.volume,
            mc,
            0.01,
            &format!(
                "m^3; MC 4e5 points (1-sigma ~0.2 %); vs pi/4 L W T = {:.3e} m^3: {:+.1} % (spheres cannot fill flat faces; extents errors {:+.1} / {:+.1} / {:+.1} %); mass {:.1} mg vs measured 52.5 mg",
                seed.shape_volume,
                seed.volume_error * 100.0,
                seed.extents_error[0] * 100.0,
                seed.extents_error[1] * 100.0,
                seed.extents_error[2] * 100.0,
                seed.mass * 1e6
            ),
        ),
    ]
}

/// The whole suite. `pour_clumps` and `pour_time` size case 7 (500 and 0.4 s by default).
pub fn run_all(pour_clumps: u32, pour_time: f64) -> (Vec<Case>, PourStats) {
    let mut cases = restitution_cases();
    cases.push(hertz_duration_case());
    cases.extend(head_on_cases());
    cases.push(cohesion_case());
    cases.extend(incline_cases());
    cases.push(rolling_case());
    cases.extend(epsd_rolling_cases());
    cases.extend(free_rotation_cases());
    cases.extend(template_cases());
    cases.extend(mesh_cases());
    let (pc, st) = pour_cases(pour_clumps, pour_time);
    cases.extend(pc);
    (cases, st)
}
