//! Kernel-level check of the contact law: the WGSL `hertz_mindlin` of
//! shaders/shared/contact.wgsl (through the `law_table` stage) against the Rust law of
//! src/physics/contact.rs on thousands of random cases covering sticking and sliding
//! contacts, rolling friction in both laws (CDT and EPSD, the EPSD spring loaded from a
//! random history) with both torque radii, particle pairs and walls, cohesion, and
//! the attractive-force clamp on and off. Runs on the software adapter in CI.

mod common;

use glam::Vec3;
use gpudem::config::{Config, RollingModel, RollingRadius, TangentialLimit};
use gpudem::gpu::law_table::{LawCase, evaluate};
use gpudem::physics::contact::{
    ContactHistory, ContactInput, LawOptions, PairParams, hertz_mindlin,
};
use rand::{RngExt, SeedableRng};

/// Relative tolerance of each output against its own scale: both sides evaluate the same
/// formulas in the same order in f32, but WGSL allows sqrt and division within 2.5 ULP
/// (lavapipe's LLVM code may fuse multiply-adds), and a result is a sum of ~20 rounded
/// terms: 1e-5 is ~80 ULP of f32, far below any difference a wrong formula makes (> 1e-2).
const REL: f32 = 1e-5;

fn log_uniform(rng: &mut impl RngExt, lo: f32, hi: f32) -> f32 {
    (lo.ln() + rng.random::<f32>() * (hi.ln() - lo.ln())).exp()
}

fn vec(rng: &mut impl RngExt, scale: f32) -> Vec3 {
    Vec3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    ) * scale
}

/// Random cases; about half slide (a large tangential history or velocity).
fn cases(seed: u64, n: usize) -> Vec<LawCase> {
    let cfg = Config::embedded_default();
    let s = cfg.scene();
    let m = &s.materials;
    let seed_seed = PairParams::new(&m.seed, &m.seed, &s.interactions.seed_seed, true);
    let seed_wall = PairParams::new(&m.seed, &m.aluminium, &s.interactions.seed_aluminium, true);
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(seed);
    (0..n)
        .map(|k| {
            let wall = k % 3 == 0;
            let mut pair = if wall { seed_wall } else { seed_seed };
            pair.mu_s = rng.random_range(0.1..1.0);
            pair.mu_r = if k % 4 == 1 {
                0.0
            } else {
                rng.random_range(0.05..0.6)
            };
            pair.cohesion = if k % 5 < 2 {
                log_uniform(&mut rng, 1e2, 1e5)
            } else {
                0.0
            };
            let radius1 = rng.random_range(0.8e-3..2.0e-3);
            let radius2 = if wall {
                f32::INFINITY
            } else {
                rng.random_range(0.8e-3..2.0e-3)
            };
            let r_eff = if wall {
                radius1
            } else {
                radius1 * radius2 / (radius1 + radius2)
            };
            let normal = vec(&mut rng, 1.0).normalize_or(Vec3::Z);
            let (sv, sw, sh) = (
                log_uniform(&mut rng, 1e-4, 1.0),
                log_uniform(&mut rng, 1e-2, 100.0),
                log_uniform(&mut rng, 1e-9, 1e-4),
            );
            // Rolling springs from far below to far above the cap mu_r F_n R (about
            // 1e-10 to 1e-5 N m over the cases' overlaps).
            let sr = log_uniform(&mut rng, 1e-14, 1e-5);
            let input = ContactInput {
                normal,
                overlap: log_uniform(&mut rng, 1e-8, 1e-4),
                r_eff,
                m_eff: log_uniform(&mut rng, 5e-6, 5e-5),
                v_rel: vec(&mut rng, sv),
                w_rel: if k % 7 == 3 {
                    Vec3::ZERO
                } else {
                    vec(&mut rng, sw)
                },
                lever1: rng.random_range(0.5e-3..3.0e-3),
                radius1,
                radius2,
                dt: log_uniform(&mut rng, 1e-6, 2e-5),
            };
            LawCase {
                input,
                pair,
                options: LawOptions {
                    // Independent of the other patterns (11 is prime to all of them).
                    rolling_model: if k % 11 < 5 {
                        RollingModel::ElasticPlasticSpringDashpot
                    } else {
                        RollingModel::ConstantDirectionalTorque
                    },
                    rolling_radius: if k % 2 == 0 {
                        RollingRadius::ContactDistance
                    } else {
                        RollingRadius::EffectiveRadius
                    },
                    // Independent of the radius and clamp patterns (k mod 5 enters).
                    rolling_torsion: k % 10 < 5,
                    clamp_attractive: k % 6 >= 3,
                    // LIGGGHTS's limit on 6 cases in 13 (13 is prime to the others).
                    tangential_limit: if k % 13 < 6 {
                        TangentialLimit::Spring
                    } else {
                        TangentialLimit::SpringAndDamping
                    },
                    // The EPSD rolling dashpot on 9 cases in 17 (17 is prime to the others),
                    // at ratios 0.1-1.
                    rolling_damping: if k % 17 < 9 {
                        0.1 * (1 + k % 10) as f32
                    } else {
                        0.0
                    },
                },
                history: if k % 8 == 0 {
                    ContactHistory::ZERO
                } else {
                    ContactHistory {
                        tangential: vec(&mut rng, sh),
                        rolling: vec(&mut rng, sr),
                    }
                },
            }
        })
        .collect()
}

/// How close the case is to the stick/slip threshold (|f_t| / (mu |f_n|) - 1, in f64): within
/// 1e-4 of it, f32 rounding may decide the branch differently on the two sides.
fn slip_margin(c: &LawCase) -> f64 {
    let i = &c.input;
    let p = &c.pair;
    let n = i.normal.as_dvec3();
    let sqrt_rd = (f64::from(i.r_eff) * f64::from(i.overlap)).sqrt();
    let s_n = 2.0 * f64::from(p.e_star) * sqrt_rd;
    let v = i.v_rel.as_dvec3();
    let v_n = v.dot(n);
    let k = 2.0 * (5.0f64 / 6.0).sqrt() * f64::from(p.beta);
    let mut f_n = 4.0 / 3.0 * f64::from(p.e_star) * sqrt_rd * f64::from(i.overlap)
        + k * (s_n * f64::from(i.m_eff)).sqrt() * v_n;
    if c.options.clamp_attractive {
        f_n = f_n.max(0.0);
    }
    let v_t = v - v_n * n;
    let h = c.history.tangential.as_dvec3();
    let h = h - h.dot(n) * n + v_t * f64::from(i.dt);
    let s_t = 8.0 * f64::from(p.g_star) * sqrt_rd;
    let f_t = -s_t * h + k * (s_t * f64::from(i.m_eff)).sqrt() * v_t;
    let cap = f64::from(p.mu_s) * f_n.abs();
    if cap == 0.0 {
        return f64::INFINITY;
    }
    f_t.length() / cap - 1.0
}

#[test]
fn the_wgsl_law_matches_the_rust_law_on_random_cases() {
    let Some(ctx) = common::gpu_or_skip("law_table") else {
        return;
    };
    for seed in 1..=3u64 {
        let table = cases(seed, 4000);
        let gpu = evaluate(&ctx, &table);
        let (mut compared, mut sliding, mut ambiguous) = (0, 0, 0);
        for (k, (c, g)) in table.iter().zip(&gpu).enumerate() {
            let margin = slip_margin(c);
            if margin.abs() < 1e-4 {
                ambiguous += 1;
                continue;
            }
            if margin > 0.0 {
                sliding += 1;
            }
            let mut h = c.history;
            let out = hertz_mindlin(&c.input, &c.pair, &c.options, &mut h);
            let close = |a: Vec3, b: Vec3, scale: f32| (a - b).length() <= REL * scale;
            // Scales: the elastic normal force bounds the force's terms; the history's
            // terms are the old history and v_t dt.
            let i = &c.input;
            let fn_el = 4.0 / 3.0 * c.pair.e_star * (i.r_eff * i.overlap).sqrt() * i.overlap;
            let f_scale = out.force.length().max(fn_el) + f32::MIN_POSITIVE;
            let h_scale = h
                .tangential
                .length()
                .max(c.history.tangential.length())
                .max(i.v_rel.length() * i.dt)
                + f32::MIN_POSITIVE;
            let t_scale = out.rolling_torque.length() + c.history.rolling.length() + 1e-30;
            assert!(
                close(g.force, out.force, f_scale),
                "seed {seed} case {k}: force gpu {:?} cpu {:?} ({c:?})",
                g.force,
                out.force
            );
            assert!(
                close(g.history.tangential, h.tangential, h_scale),
                "seed {seed} case {k}: history gpu {:?} cpu {h:?} ({c:?})",
                g.history
            );
            assert!(
                close(g.history.rolling, h.rolling, t_scale),
                "seed {seed} case {k}: rolling history gpu {:?} cpu {h:?} ({c:?})",
                g.history
            );
            assert!(
                close(g.rolling, out.rolling_torque, t_scale),
                "seed {seed} case {k}: rolling gpu {:?} cpu {:?} ({c:?})",
                g.rolling,
                out.rolling_torque
            );
            compared += 1;
        }
        eprintln!(
            "seed {seed}: {compared} cases compared ({sliding} sliding), {ambiguous} at the stick/slip threshold skipped"
        );
        // The table must exercise both branches, and the skipped cases must stay rare.
        assert!(
            sliding > compared / 10 && sliding < compared * 9 / 10,
            "{sliding} of {compared} slide"
        );
        assert!(ambiguous < table.len() / 100, "{ambiguous} ambiguous cases");
    }
}
