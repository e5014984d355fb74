//! The contact law: EDEM's Hertz-Mindlin (no slip) with Coulomb friction, and rolling
//! friction as the constant directional torque (CDT, EDEM's standard) or the
//! elastic-plastic spring-dashpot law (EPSD, type C).
//!
//! Source: EDEM 2.x-2023 Theory Reference Guide, "Hertz-Mindlin (no slip) contact model"
//! and "Rolling friction"; Tsuji, Tanaka & Ishida (1992) for the damping form;
//! Mindlin & Deresiewicz (1953) for the tangential stiffness.
//!
//! With overlap delta, effective radius R* (1/R* = 1/R1 + 1/R2; R* = R1 against a wall),
//! effective Young's modulus E* (1/E* = (1-nu1^2)/E1 + (1-nu2^2)/E2), effective shear
//! modulus G* (1/G* = (2-nu1)/G1 + (2-nu2)/G2) and effective mass m* (1/m* = 1/m1 + 1/m2;
//! m* = m1 against a wall; for clumps the clump masses):
//!
//! - normal:      F_n = 4/3 E* sqrt(R*) delta^(3/2)
//! - normal damping:  F_n^d = -2 sqrt(5/6) beta sqrt(S_n m*) v_n,  S_n = 2 E* sqrt(R* delta)
//! - tangential:  F_t = -S_t delta_t,  S_t = 8 G* sqrt(R* delta), delta_t the accumulated
//!   tangential displacement (contact history)
//! - tangential damping: F_t^d = -2 sqrt(5/6) beta sqrt(S_t m*) v_t
//! - beta = ln e / sqrt(ln^2 e + pi^2) (negative, so the damping opposes the motion)
//! - Coulomb: |F_t| <= mu_s |F_n|; when exceeded the spring is reset to the slip limit.
//!   `contact.tangential_limit` says what is bounded: the spring plus dashpot force
//!   (default), or, as LIGGGHTS 3.8's `tangential_model history` does (read in its
//!   source, `tangential_model_history.h`), the spring alone: the contact slides when
//!   S_t |delta_t| > mu_s |F_n|, the force is then the spring scaled onto the limit with no
//!   dashpot, and the spring is set to match it.
//! - rolling (CDT): tau = -mu_r F_n R_i w_hat, w_hat the unit relative angular velocity,
//!   R_i the distance from the body's centre of mass to the contact point (EDEM), or
//!   R1 R2 / (R1 + R2) as an option.
//! - rolling (EPSD, `effects.rolling_friction.model = "elastic_plastic_spring_dashpot"`;
//!   Ai, Chen, Rotter & Ooi (2011), "Assessment of rolling resistance models in discrete
//!   element simulations", model type C; the form of LIGGGHTS 3.8's `rolling_model epsd2`,
//!   with its rolling dashpot as an option): a rolling spring whose torque is the contact's history,
//!   M <- M - k_r w_r dt with k_r = S_t R_r^2 (S_t the tangential stiffness above, R_r the
//!   rolling radius), capped at |M| <= mu_r |F_n| R_r (full mobilisation, where the law
//!   turns into the CDT torque). w_r is the relative rotation, less its normal (torsion)
//!   part when `torsion` is off. A resting contact holds a steady torque instead of the
//!   CDT's full torque reversing with the sign of a tiny rotation at every step.
//!   With `effects.rolling_friction.viscous_damping` = eta_r > 0, type C's rolling dashpot
//!   (LIGGGHTS's `epsd`) adds -C_r w_r, C_r = 2 eta_r sqrt(I_r k_r) ([`rolling_inertia`]),
//!   while the spring is below its cap, and nothing at full mobilisation (Ai et al.'s
//!   f = 0); the history keeps the spring's torque alone.
//! - cohesion (effect `cohesion`, simplified JKR: EDEM Theory Reference Guide, "Linear
//!   Cohesion"): an attractive normal force F_c = k A, k the cohesion energy density
//!   (J/m^3) and A = pi a^2 = pi R* delta the Hertz contact area (a^2 = R* delta). It is
//!   added to the normal force after the Coulomb and rolling limits, which keep using the
//!   Hertz-Mindlin normal force (as EDEM layers its cohesion on Hertz-Mindlin); it acts
//!   only while the spheres overlap, so it stores no energy across a separation.
//!
//! Contract: a law reads a [`ContactInput`] (geometry, relative velocities, pair
//! parameters), reads and writes the contact's tangential history, and writes a
//! [`ContactOutput`] (force on body 1 and rolling torque on body 1, world frame). The
//! caller applies -force and the opposite rolling torque to body 2, and the lever-arm
//! torques to both.

use crate::config::{PairCoefficients, RollingModel, RollingRadius, TangentialLimit};
use glam::Vec3;

/// The overlap a contact law sees against a compliant wall that yields at `yield_force`
/// (N; 0 or less: rigid, `overlap` unchanged), for a sphere of radius `radius` (m) and
/// the pair's effective modulus `e_star` (Pa): `overlap` capped at Hertz's overlap for
/// that force, delta_y = (3 F / (4 E* sqrt R))^(2/3), m. Beyond it the elastic normal
/// force stays at F (4/3 E* sqrt(R) delta_y^(3/2) = F) however far the sphere presses in,
/// and it springs back the same way (the plateau is elastic: the damping alone
/// dissipates). The WGSL pipeline applies the same formula
/// (shaders/shared/contact.wgsl, `yielded_overlap`).
pub fn yielded_overlap(overlap: f32, yield_force: f32, e_star: f32, radius: f32) -> f32 {
    if yield_force <= 0.0 {
        return overlap;
    }
    let d_y = (3.0 * yield_force / (4.0 * e_star * radius.sqrt())).powf(2.0 / 3.0);
    overlap.min(d_y)
}

/// Damping ratio from the coefficient of restitution, EDEM/Tsuji form:
/// beta = ln e / sqrt(ln^2 e + pi^2). Zero for e = 1 (undamped).
pub fn beta(restitution: f32) -> f32 {
    let l = restitution.ln();
    l / (l * l + std::f32::consts::PI * std::f32::consts::PI).sqrt()
}

/// Parameters of one material pair, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairParams {
    /// Effective Young's modulus E*, Pa.
    pub e_star: f32,
    /// Effective shear modulus G*, Pa.
    pub g_star: f32,
    /// Damping ratio beta (<= 0).
    pub beta: f32,
    /// Static friction coefficient.
    pub mu_s: f32,
    /// Rolling friction coefficient (0 when rolling friction is off).
    pub mu_r: f32,
    /// Cohesion energy density k, J/m^3 (0 = no cohesion).
    pub cohesion: f32,
}

impl PairParams {
    /// From two materials (E, nu, G) and the pair coefficients.
    pub fn new(
        m1: &crate::config::Material,
        m2: &crate::config::Material,
        c: &PairCoefficients,
        rolling: bool,
    ) -> PairParams {
        let (e1, e2) = (m1.young_modulus(), m2.young_modulus());
        let e_star =
            1.0 / ((1.0 - m1.poisson_ratio.powi(2)) / e1 + (1.0 - m2.poisson_ratio.powi(2)) / e2);
        let g_star = 1.0
            / ((2.0 - m1.poisson_ratio) / m1.shear_modulus
                + (2.0 - m2.poisson_ratio) / m2.shear_modulus);
        PairParams {
            e_star: e_star as f32,
            g_star: g_star as f32,
            beta: beta(c.restitution as f32),
            mu_s: c.static_friction as f32,
            mu_r: if rolling {
                c.rolling_friction as f32
            } else {
                0.0
            },
            cohesion: 0.0,
        }
    }

    /// The same pair with cohesion energy density `k`, J/m^3.
    pub fn with_cohesion(self, k: f64) -> PairParams {
        PairParams {
            cohesion: k as f32,
            ..self
        }
    }
}

/// Options of the law that change the answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOptions {
    /// The rolling friction law.
    pub rolling_model: RollingModel,
    /// Which radius the rolling torque uses.
    pub rolling_radius: RollingRadius,
    /// Keep the rolling torque's component along the normal (EDEM); `false` removes it
    /// (LIGGGHTS's CDT default: rolling resistance without torsion resistance).
    pub rolling_torsion: bool,
    /// Clamp the damped normal force at zero (EDEM does not).
    pub clamp_attractive: bool,
    /// What the Coulomb limit bounds (see the module docs).
    pub tangential_limit: TangentialLimit,
    /// The EPSD rolling dashpot's damping ratio eta_r (0 = none; see the module docs).
    pub rolling_damping: f32,
}

/// What a contact law reads.
#[derive(Debug, Clone, Copy)]
pub struct ContactInput {
    /// Unit normal pointing from body 2 to body 1.
    pub normal: Vec3,
    /// Overlap, m (> 0).
    pub overlap: f32,
    /// Effective radius R*, m.
    pub r_eff: f32,
    /// Effective mass m*, kg.
    pub m_eff: f32,
    /// Relative velocity of body 1 w.r.t. body 2 at the contact point, m/s.
    pub v_rel: Vec3,
    /// Relative angular velocity w1 - w2, rad/s.
    pub w_rel: Vec3,
    /// Distance from body 1's centre of mass to the contact point, m.
    pub lever1: f32,
    /// Sphere radii of the two spheres in contact (R2 = infinity for a wall), m.
    pub radius1: f32,
    /// See `radius1`.
    pub radius2: f32,
    /// Time step, s (to advance the tangential spring).
    pub dt: f32,
}

/// What a contact remembers from one step to the next (zero: a new contact).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactHistory {
    /// Accumulated tangential displacement delta_t, m.
    pub tangential: Vec3,
    /// The rolling spring's torque on body 1 (EPSD; zero under CDT), N m.
    pub rolling: Vec3,
}

impl ContactHistory {
    /// No memory: a contact that has just begun.
    pub const ZERO: ContactHistory = ContactHistory {
        tangential: Vec3::ZERO,
        rolling: Vec3::ZERO,
    };

    /// True when the contact remembers nothing (it need not be stored).
    pub fn is_zero(&self) -> bool {
        self.tangential == Vec3::ZERO && self.rolling == Vec3::ZERO
    }
}

/// What a contact law writes.
#[derive(Debug, Clone, Copy, Default)]
pub struct ContactOutput {
    /// Force on body 1 at the contact point, N (body 2 gets the opposite).
    pub force: Vec3,
    /// Rolling torque on body 1, N m (body 2 gets the opposite for particle pairs).
    pub rolling_torque: Vec3,
    /// Normal force magnitude (may be negative at the end of a contact when not clamped), N.
    pub normal_force: f32,
}

/// The moment of inertia I_r of the EPSD rolling dashpot, kg m^2: a sphere rolling about
/// its contact point has I + m R^2 = 7/5 m R^2, and a pair the reduced value of its two
/// spheres, 1.4 (m1 R1^2)(m2 R2^2) / (m1 R1^2 + m2 R2^2) (as LIGGGHTS's `epsd`). With one
/// effective mass m* for the pair this is 1.4 m* R1 R2, exact for equal spheres of equal
/// bodies (the ring templates have one sphere radius; with the inscribed layout's unequal
/// spheres it is an approximation); against a wall 1.4 m* R1^2. m* is the bodies' (the
/// clumps') effective mass.
pub fn rolling_inertia(inp: &ContactInput) -> f32 {
    let r2 = if inp.radius2.is_finite() {
        inp.radius2
    } else {
        inp.radius1
    };
    1.4 * inp.m_eff * inp.radius1 * r2
}

/// Hertz-Mindlin (no slip) + rolling friction (CDT or EPSD) + linear (simplified JKR)
/// cohesion. `history` (the tangential displacement, and the rolling spring's torque under
/// EPSD) is read and updated.
pub fn hertz_mindlin(
    inp: &ContactInput,
    p: &PairParams,
    opt: &LawOptions,
    history: &mut ContactHistory,
) -> ContactOutput {
    let n = inp.normal;
    let sqrt_rd = (inp.r_eff * inp.overlap).sqrt();
    let sqrt56 = (5.0f32 / 6.0).sqrt();
    // Normal: elastic + damping.
    let fn_el = 4.0 / 3.0 * p.e_star * sqrt_rd * inp.overlap;
    let s_n = 2.0 * p.e_star * sqrt_rd;
    let v_n = inp.v_rel.dot(n);
    // Damping opposes the normal relative velocity: with c = -2 sqrt(5/6) beta sqrt(S_n m*)
    // (> 0 since beta <= 0) the force on body 1 along n is -c v_n (v_n < 0 while approaching).
    let fn_damp = 2.0 * sqrt56 * p.beta * (s_n * inp.m_eff).sqrt() * v_n;
    let mut f_n = fn_el + fn_damp;
    if opt.clamp_attractive {
        f_n = f_n.max(0.0);
    }
    // Tangential: rotate the history into the current tangent plane, advance, cap.
    let v_t = inp.v_rel - v_n * n;
    let old = history.tangential;
    let mut dt_hist = old - old.dot(n) * n;
    dt_hist += v_t * inp.dt;
    let s_t = 8.0 * p.g_star * sqrt_rd;
    let ft_spring = -s_t * dt_hist;
    let ft_damp = 2.0 * sqrt56 * p.beta * (s_t * inp.m_eff).sqrt() * v_t;
    let mut f_t = ft_spring + ft_damp;
    let cap = p.mu_s * f_n.abs();
    let ft_mag = f_t.length();
    if opt.tangential_limit == TangentialLimit::Spring {
        // LIGGGHTS: the spring alone decides; sliding drops the dashpot.
        let spring_mag = ft_spring.length();
        if spring_mag > cap {
            // A spring above the limit has S_t > 0, so the division is safe.
            f_t = ft_spring * (cap / spring_mag);
            dt_hist = -f_t / s_t;
        }
    } else if ft_mag > cap {
        // Sliding: the force sits at the Coulomb limit; the spring is reset to match it.
        if ft_mag > 0.0 {
            f_t *= cap / ft_mag;
        }
        dt_hist = if s_t > 0.0 {
            -(f_t - ft_damp) / s_t
        } else {
            Vec3::ZERO
        };
        // Keep the spring within the limit too (it would otherwise store more than mu F_n).
        let lim = cap / s_t.max(f32::MIN_POSITIVE);
        if dt_hist.length() > lim {
            dt_hist = dt_hist.normalize_or_zero() * lim;
        }
    }
    history.tangential = dt_hist;
    let r = match opt.rolling_radius {
        RollingRadius::ContactDistance => inp.lever1,
        RollingRadius::EffectiveRadius => {
            if inp.radius2.is_finite() {
                inp.radius1 * inp.radius2 / (inp.radius1 + inp.radius2)
            } else {
                inp.radius1
            }
        }
    };
    let mut rolling_torque = Vec3::ZERO;
    match opt.rolling_model {
        RollingModel::ConstantDirectionalTorque => {
            // A constant torque against the relative rotation; no rolling memory.
            history.rolling = Vec3::ZERO;
            let w = inp.w_rel.length();
            if p.mu_r > 0.0 && w > 1e-12 {
                rolling_torque = -p.mu_r * f_n.abs() * r * (inp.w_rel / w);
                if !opt.rolling_torsion {
                    rolling_torque -= rolling_torque.dot(n) * n;
                }
            }
        }
        RollingModel::ElasticPlasticSpringDashpot => {
            // A rolling spring k_r = S_t R_r^2 loaded by the relative rotation, capped at
            // full mobilisation mu_r |F_n| R_r (no cap above zero: rolling friction off).
            let mut spring = Vec3::ZERO;
            if p.mu_r > 0.0 {
                let mut w_r = inp.w_rel;
                if !opt.rolling_torsion {
                    w_r -= w_r.dot(n) * n;
                }
                let k_r = s_t * r * r;
                spring = history.rolling - k_r * inp.dt * w_r;
                let m_max = p.mu_r * f_n.abs() * r;
                let m_len = spring.length();
                rolling_torque = if m_len > m_max {
                    spring *= m_max / m_len;
                    spring
                } else if opt.rolling_damping > 0.0 {
                    // Type C's dashpot, below the cap only: C_r = 2 eta_r sqrt(I_r k_r).
                    let i_r = rolling_inertia(inp);
                    spring - 2.0 * opt.rolling_damping * (i_r * k_r).sqrt() * w_r
                } else {
                    spring
                };
            }
            // The history holds the spring alone, never the dashpot.
            history.rolling = spring;
        }
    }
    // Cohesion: attraction k pi R* delta along -n, after the friction and rolling limits.
    let f_n = f_n - p.cohesion * std::f32::consts::PI * inp.r_eff * inp.overlap;
    ContactOutput {
        force: f_n * n + f_t,
        rolling_torque,
        normal_force: f_n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Seed-like pair parameters (E* 2.4 MPa, G* 0.9 MPa, e = 0.3, mu_s 0.7) with rolling
    /// friction `mu_r`, no cohesion.
    fn pair(mu_r: f32) -> PairParams {
        PairParams {
            e_star: 2.4e6,
            g_star: 0.9e6,
            beta: beta(0.3),
            mu_s: 0.7,
            mu_r,
            cohesion: 0.0,
        }
    }

    /// A contact of two 2.4 mm spheres overlapping by 0.2 mm along z, no relative
    /// translation, relative rotation `w_rel` (rad/s).
    fn resting(w_rel: Vec3) -> ContactInput {
        ContactInput {
            normal: Vec3::Z,
            overlap: 2.0e-4,
            r_eff: 1.2e-3,
            m_eff: 3.0e-5,
            v_rel: Vec3::ZERO,
            w_rel,
            lever1: 2.3e-3,
            radius1: 2.4e-3,
            radius2: 2.4e-3,
            dt: 1e-5,
        }
    }

    /// A static contact (no relative motion, no history): the normal force is the Hertz
    /// force minus the cohesion k pi R* delta, to f32 rounding.
    #[test]
    fn cohesion_subtracts_k_times_the_hertz_contact_area() {
        let (p, inp) = (pair(0.0), resting(Vec3::ZERO));
        let opt = LawOptions {
            rolling_model: RollingModel::ConstantDirectionalTorque,
            rolling_radius: RollingRadius::ContactDistance,
            rolling_torsion: true,
            clamp_attractive: false,
            tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
            rolling_damping: 0.0,
        };
        let hertz = 4.0 / 3.0 * 2.4e6 * (1.2e-3f64).sqrt() * (2.0e-4f64).powf(1.5);
        let k = 8000.0;
        let attraction = k * std::f64::consts::PI * 1.2e-3 * 2.0e-4;
        let (mut h1, mut h2) = (ContactHistory::ZERO, ContactHistory::ZERO);
        let plain = hertz_mindlin(&inp, &p, &opt, &mut h1);
        let moist = hertz_mindlin(&inp, &p.with_cohesion(k), &opt, &mut h2);
        assert!((f64::from(plain.normal_force) - hertz).abs() < 1e-5 * hertz);
        let want = hertz - attraction;
        assert!(
            (f64::from(moist.normal_force) - want).abs() < 1e-5 * hertz,
            "{} vs {want}",
            moist.normal_force
        );
        assert!((f64::from(moist.force.z) - want).abs() < 1e-5 * hertz);
    }

    /// The EPSD rolling dashpot of type C: below the cap the torque is the spring's
    /// (history - k_r dt w_r, k_r = S_t R^2) minus C_r w_r, C_r = 2 eta_r sqrt(I_r k_r),
    /// I_r = 1.4 m* R1 R2, and the history keeps the spring alone; at full mobilisation
    /// the torque is the capped spring and the dashpot adds nothing (Ai et al.'s f = 0).
    #[test]
    fn the_rolling_dashpot_acts_below_the_cap_only_and_is_never_remembered() {
        let eta = 0.4f32;
        let opt = |rolling_damping| LawOptions {
            rolling_model: RollingModel::ElasticPlasticSpringDashpot,
            rolling_radius: RollingRadius::ContactDistance,
            rolling_torsion: true,
            clamp_attractive: false,
            tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
            rolling_damping,
        };
        let p = pair(0.4);
        let inp = resting(Vec3::new(0.0, 2.0e-3, 0.0));
        let s_t = 8.0 * 0.9e6 * (1.2e-3f64 * 2.0e-4).sqrt();
        let k_r = s_t * 2.3e-3f64.powi(2);
        let c_r = 2.0 * f64::from(eta) * (1.4 * 3.0e-5 * 2.4e-3 * 2.4e-3 * k_r).sqrt();
        let spring = -k_r * 1e-5 * 2.0e-3;
        let (mut h0, mut h1) = (ContactHistory::ZERO, ContactHistory::ZERO);
        let plain = hertz_mindlin(&inp, &p, &opt(0.0), &mut h0);
        let damped = hertz_mindlin(&inp, &p, &opt(eta), &mut h1);
        let want = spring - c_r * 2.0e-3;
        assert!((f64::from(plain.rolling_torque.y) - spring).abs() < 1e-5 * spring.abs());
        assert!(
            (f64::from(damped.rolling_torque.y) - want).abs() < 1e-5 * want.abs(),
            "{} vs {want}",
            damped.rolling_torque.y
        );
        assert_eq!(
            h1.rolling, h0.rolling,
            "the dashpot must not enter the history"
        );
        // A spring already at its cap: the torque is the cap, with or without the dashpot.
        let cap = 0.4 * plain.normal_force * 2.3e-3;
        let full = ContactHistory {
            tangential: Vec3::ZERO,
            rolling: Vec3::new(0.0, -2.0 * cap, 0.0),
        };
        let (mut f0, mut f1) = (full, full);
        let at_cap = hertz_mindlin(&inp, &p, &opt(0.0), &mut f0);
        let at_cap_damped = hertz_mindlin(&inp, &p, &opt(eta), &mut f1);
        assert!((at_cap.rolling_torque.y + cap).abs() < 1e-5 * cap);
        assert_eq!(at_cap_damped.rolling_torque, at_cap.rolling_torque);
        assert_eq!(f1.rolling, f0.rolling);
    }

    /// The rolling torque with and without its torsion part: with, it is -mu_r |F_n| R
    /// times the unit relative rotation (EDEM's CDT); without, the component along the
    /// normal is gone and the rolling part is unchanged (LIGGGHTS's CDT default).
    #[test]
    fn torsion_off_removes_only_the_normal_part_of_the_rolling_torque() {
        // Rolling about x and spinning about the normal z: |w| = 5 rad/s.
        let (p, inp) = (pair(0.4), resting(Vec3::new(3.0, 0.0, 4.0)));
        let law = |torsion: bool| {
            let opt = LawOptions {
                rolling_model: RollingModel::ConstantDirectionalTorque,
                rolling_radius: RollingRadius::ContactDistance,
                rolling_torsion: torsion,
                clamp_attractive: false,
                tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
                rolling_damping: 0.0,
            };
            let mut history = ContactHistory::ZERO;
            hertz_mindlin(&inp, &p, &opt, &mut history)
        };
        let (with, without) = (law(true), law(false));
        let hertz = 4.0 / 3.0 * 2.4e6 * (1.2e-3f32).sqrt() * (2.0e-4f32).powf(1.5);
        let m = 0.4 * hertz * 2.3e-3;
        let tol = 1e-5 * m;
        assert!((with.rolling_torque - Vec3::new(-0.6 * m, 0.0, -0.8 * m)).length() < tol);
        assert!((without.rolling_torque - Vec3::new(-0.6 * m, 0.0, 0.0)).length() < tol);
    }

    /// EPSD against its closed forms: from no history, one step loads the rolling spring
    /// by -k_r w dt with k_r = S_t R^2 = 8 G* sqrt(R* delta) R^2 (well below the cap); a
    /// spring loaded beyond the cap comes back at mu_r |F_n| R along its own direction;
    /// torsion off drops the increment's normal part only; CDT keeps no rolling memory.
    #[test]
    fn epsd_loads_a_rolling_spring_and_caps_it_at_full_mobilisation() {
        let p = pair(0.4);
        let opt = |model, torsion| LawOptions {
            rolling_model: model,
            rolling_radius: RollingRadius::ContactDistance,
            rolling_torsion: torsion,
            clamp_attractive: false,
            tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
            rolling_damping: 0.0,
        };
        let epsd = RollingModel::ElasticPlasticSpringDashpot;
        let w = Vec3::new(0.3, 0.0, 0.4);
        let inp = resting(w);
        let (r, sqrt_rd) = (2.3e-3f64, (1.2e-3f64 * 2.0e-4).sqrt());
        let k_r = 8.0 * 0.9e6 * sqrt_rd * r * r;
        let hertz = 4.0 / 3.0 * 2.4e6 * sqrt_rd * 2.0e-4;
        let cap = 0.4 * hertz * r;
        // One step from rest: -k_r w dt, 1e-5 of the cap-free value (f32 rounding).
        let mut h = ContactHistory::ZERO;
        let out = hertz_mindlin(&inp, &p, &opt(epsd, true), &mut h);
        let want = -k_r * 1e-5 * w.as_dvec3();
        assert!(
            want.length() < 1e-3 * cap,
            "the test case must stay below the cap"
        );
        assert!((out.rolling_torque.as_dvec3() - want).length() < 1e-5 * want.length());
        assert_eq!(h.rolling, out.rolling_torque);
        // Torsion off: the increment loses its normal (z) part.
        let mut h = ContactHistory::ZERO;
        let out = hertz_mindlin(&inp, &p, &opt(epsd, false), &mut h);
        let want = -k_r * 1e-5 * glam::DVec3::new(0.3, 0.0, 0.0);
        assert!((out.rolling_torque.as_dvec3() - want).length() < 1e-5 * want.length());
        // Beyond the cap: scaled back onto it, direction kept.
        let big = Vec3::new(3.0, -4.0, 0.0) * (10.0 * cap as f32);
        let mut h = ContactHistory {
            tangential: Vec3::ZERO,
            rolling: big,
        };
        let out = hertz_mindlin(&resting(Vec3::ZERO), &p, &opt(epsd, true), &mut h);
        let got = out.rolling_torque.as_dvec3();
        assert!(
            (got.length() - cap).abs() < 1e-5 * cap,
            "{} vs {cap}",
            got.length()
        );
        assert!(got.normalize().dot(big.as_dvec3().normalize()) > 1.0 - 1e-6);
        // CDT clears any rolling memory.
        let mut h = ContactHistory {
            tangential: Vec3::ZERO,
            rolling: big,
        };
        hertz_mindlin(
            &inp,
            &p,
            &opt(RollingModel::ConstantDirectionalTorque, true),
            &mut h,
        );
        assert_eq!(h.rolling, Vec3::ZERO);
    }

    /// `contact.tangential_limit`, against the closed form on a contact sliding along x
    /// (no normal motion, so F_n is the Hertz force and the limit mu_s F_n is known):
    /// with the spring at 0.9 of the limit and a dashpot worth 0.2 of it, the default form
    /// slides (|F_t| = limit) while LIGGGHTS's does not (F_t = spring + dashpot, 1.1 of the
    /// limit, spring kept); with the spring at 1.5 of the limit LIGGGHTS's form gives the
    /// spring's direction at the limit, no dashpot, and a spring set back to limit / S_t.
    /// Tolerance 1e-5 relative: f32 rounding of a few operations.
    #[test]
    fn the_liggghts_limit_bounds_the_spring_alone_and_drops_the_dashpot_when_sliding() {
        let p = pair(0.0);
        let (r_eff, overlap, m_eff, dt) = (1.2e-3f64, 2.0e-4f64, 3.0e-5f64, 1e-5f64);
        let sqrt_rd = (r_eff * overlap).sqrt();
        let limit = 0.7 * 4.0 / 3.0 * 2.4e6 * sqrt_rd * overlap;
        let s_t = 8.0 * 0.9e6 * sqrt_rd;
        let damp_per_v =
            2.0 * (5.0f64 / 6.0).sqrt() * f64::from(p.beta).abs() * (s_t * m_eff).sqrt();
        let v = 0.2 * limit / damp_per_v;
        let opt = |tangential_limit| LawOptions {
            rolling_model: RollingModel::ConstantDirectionalTorque,
            rolling_radius: RollingRadius::ContactDistance,
            rolling_torsion: true,
            clamp_attractive: false,
            tangential_limit,
            rolling_damping: 0.0,
        };
        let run = |spring: f64, limit_form| {
            let inp = ContactInput {
                v_rel: Vec3::new(v as f32, 0.0, 0.0),
                ..resting(Vec3::ZERO)
            };
            // History such that the advanced spring is `spring` x the limit, along -x.
            let mut h = ContactHistory {
                tangential: Vec3::new((spring * limit / s_t - v * dt) as f32, 0.0, 0.0),
                rolling: Vec3::ZERO,
            };
            let out = hertz_mindlin(&inp, &p, &opt(limit_form), &mut h);
            (
                f64::from(out.force.x),
                f64::from(out.force.y),
                f64::from(h.tangential.x),
            )
        };
        let close = |a: f64, b: f64| (a - b).abs() < 1e-5 * b.abs();
        // The dashpot alone would tip it over the limit.
        let (fx, _, hx) = run(0.9, TangentialLimit::SpringAndDamping);
        assert!(close(fx, -limit), "default form: {fx} vs {}", -limit);
        assert!(
            hx < 0.9 * limit / s_t,
            "default form resets the spring: {hx}"
        );
        let (fx, _, hx) = run(0.9, TangentialLimit::Spring);
        assert!(
            close(fx, -1.1 * limit),
            "LIGGGHTS form: {fx} vs {}",
            -1.1 * limit
        );
        assert!(close(hx, 0.9 * limit / s_t), "spring kept: {hx}");
        // The spring alone beyond the limit: its direction, at the limit, no dashpot.
        let (fx, fy, hx) = run(1.5, TangentialLimit::Spring);
        assert!(
            close(fx, -limit) && fy == 0.0,
            "sliding: {fx} vs {}",
            -limit
        );
        assert!(
            close(hx, limit / s_t),
            "spring set back: {hx} vs {}",
            limit / s_t
        );
    }
}
