//! Rolling and free rotation: the rolling-friction deceleration under both laws, the EPSD
//! law's spring and its cap, and the torque-free rotation of a clump.

use super::*;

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
    let dt = m.step(R);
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
pub(super) fn rolling_deceleration_on(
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

/// The relative spin's first two interior maxima of `w` (sampled every `dt` s from t = 0),
/// each refined by a parabola through its three samples: (time s, value).
fn first_two_peaks(w: &[f64], dt: f64) -> Option<[(f64, f64); 2]> {
    let mut peaks = Vec::new();
    for i in 1..w.len().saturating_sub(1) {
        let (y0, y1, y2) = (w[i - 1], w[i], w[i + 1]);
        if y1 > 0.0 && y0 < y1 && y1 >= y2 {
            let curv = y0 - 2.0 * y1 + y2;
            let p = if curv < 0.0 {
                0.5 * (y0 - y2) / curv
            } else {
                0.0
            };
            peaks.push(((i as f64 + p) * dt, y1 - 0.25 * (y0 - y2) * p));
            if peaks.len() == 2 {
                return Some([peaks[0], peaks[1]]);
            }
        }
    }
    None
}

/// Case 5c: the EPSD rolling dashpot (Ai et al. 2011 type C, `viscous_damping` eta_r).
///
/// Two equal spheres (R = 2 mm) in zero gravity are held together at their equilibrium
/// overlap delta = R* (3 pi k / (4 E*))^2 by cohesion (k = 1e5 J/m^3), and spun in
/// opposite senses about an axis across the normal, so that their surfaces roll on each
/// other without slip (no relative velocity at the contact, no tangential force). Each
/// sphere then turns about its own fixed centre under the rolling torque alone, and the
/// relative angle theta obeys I theta'' = -2 (k_r theta + C_r theta'): a damped oscillator
/// with omega_0 = sqrt(2 k_r / I) and damping ratio zeta = C_r / (I omega_0), where
/// k_r = S_t R_r^2 (S_t = 8 G* sqrt(R* delta), R_r = R - delta/2 the contact distance),
/// C_r = 2 eta_r sqrt(I_r k_r), I_r = 1.4 m* R^2 ([`crate::physics::contact::rolling_inertia`])
/// and I the sphere's own moment of inertia. The spin is 0.3 of what would load the
/// spring to its cap mu_r F_n R_r, so the law stays in its elastic branch. Measured from
/// the first two maxima of the relative spin: the damping ratio at eta_r = 0.1 (and at 0:
/// the spring alone must not damp) and the damped period 2 pi / (omega_0 sqrt(1 - zeta^2)).
pub fn epsd_dashpot_cases_on(engine: Engine<'_>) -> Vec<Case> {
    let m = mats();
    let (k, mu_r, eta) = (1.0e5, 0.3, 0.1f64);
    let pp = pair(&m.seed, &m.seed, 0.3, 0.5, mu_r).with_cohesion(k);
    let r_eff = R / 2.0;
    let e_star = f64::from(pp.e_star);
    let delta = r_eff * (3.0 * std::f64::consts::PI * k / (4.0 * e_star)).powi(2);
    let tpl = sphere_template(R, m.seed.density, 64);
    let (mass, inertia) = (tpl.mass, tpl.inertia[1]);
    let s_t = 8.0 * f64::from(pp.g_star) * (r_eff * delta).sqrt();
    let lever = R - delta / 2.0;
    let k_r = s_t * lever * lever;
    let omega0 = (2.0 * k_r / inertia).sqrt();
    let i_r = 1.4 * (mass / 2.0) * R * R;
    let f_n = k * std::f64::consts::PI * r_eff * delta;
    // Spring amplitude k_r w_rel / omega0 at 0.3 of the cap.
    let w_rel = 0.3 * mu_r * f_n * lever * omega0 / k_r;
    let dt = 2.0 * std::f64::consts::PI / omega0 / 400.0;
    let run = |eta_r: f64| -> Option<[(f64, f64); 2]> {
        let mut w = World::new(
            Vec3::ZERO,
            dt as f32,
            pp,
            pp,
            LawOptions {
                rolling_model: RollingModel::ElasticPlasticSpringDashpot,
                rolling_damping: eta_r as f32,
                ..options(false)
            },
        );
        let t = w.add_template(tpl.clone());
        let x = (R - delta / 2.0) as f32;
        let spin = Vec3::new(0.0, (w_rel / 2.0) as f32, 0.0);
        w.add_body(t, Vec3::new(-x, 0.0, 0.0), Quat::IDENTITY, Vec3::ZERO, spin);
        w.add_body(t, Vec3::new(x, 0.0, 0.0), Quat::IDENTITY, Vec3::ZERO, -spin);
        let mut s = Stepper::new(engine, w);
        let mut samples = vec![w_rel];
        for _ in 0..1000 {
            s.steps(1);
            let w = s.world();
            samples.push(f64::from(w.bodies[0].w_world().y - w.bodies[1].w_world().y));
        }
        first_two_peaks(&samples, dt)
    };
    let zeta_of = |p: Option<[(f64, f64); 2]>| {
        p.map_or(f64::NAN, |[(_, a), (_, b)]| {
            let d = (a / b).ln();
            d / (4.0 * std::f64::consts::PI.powi(2) + d * d).sqrt()
        })
    };
    let damped = run(eta);
    let zeta_want = 2.0 * eta * (i_r * k_r).sqrt() / (inertia * omega0);
    let period_want = 2.0 * std::f64::consts::PI / (omega0 * (1.0 - zeta_want * zeta_want).sqrt());
    let period = damped.map_or(f64::NAN, |[(t1, _), (t2, _)]| t2 - t1);
    vec![
        relative_case(
            "EPSD rolling dashpot: two spheres rolling on each other ring down at zeta = C_r / (I omega_0), eta_r = 0.1",
            zeta_of(damped),
            zeta_want,
            0.02,
            "damping ratio from the first two maxima of the relative spin (400 steps a period; parabolic peaks)",
        ),
        relative_case(
            "EPSD rolling spring: the damped period 2 pi / (omega_0 sqrt(1 - zeta^2)), omega_0 = sqrt(2 k_r / I)",
            period,
            period_want,
            0.01,
            "s, between the first two maxima",
        ),
        case(
            "EPSD rolling spring without its dashpot (eta_r = 0): damping ratio",
            zeta_of(run(0.0)),
            0.0,
            0.002,
            "the spring alone stores and returns the rolling energy (symplectic steps)",
        ),
    ]
}

/// [`epsd_dashpot_cases_on`] the CPU reference.
pub fn epsd_dashpot_cases() -> Vec<Case> {
    epsd_dashpot_cases_on(Engine::Cpu)
}
