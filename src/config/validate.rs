//! The rules a scene must satisfy. Each broken rule is reported with the field's dotted
//! path, the value found and the rule, e.g.
//! `interactions.seed_seed.restitution = 1.3: must be in (0, 1]`.

use super::{CALIBRATABLE_PARAMETERS, Material, PairCoefficients, SceneFile, SizeDistribution};
use std::fmt;

mod meter_rules;
mod model_rules;
use model_rules::model_rules;

/// One broken rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Dotted path of the field, e.g. `materials.seed.poisson_ratio`.
    pub path: String,
    /// The value found, as written.
    pub value: String,
    /// The rule it breaks.
    pub rule: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: {}", self.path, self.value, self.rule)
    }
}

/// Why a config was refused. The CLI maps every variant to exit code 2.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {message}")]
    Io {
        /// The path.
        path: String,
        /// The OS error.
        message: String,
    },
    /// Not TOML, a wrong type, a missing or an unknown field.
    #[error("config {source_name} does not parse: {message}")]
    Parse {
        /// File name or `<embedded ...>`.
        source_name: String,
        /// The parser's message (with line and column).
        message: String,
    },
    /// Parsed, but values break rules.
    #[error("config is invalid ({} problem{}):\n{}", .0.len(), if .0.len() == 1 { "" } else { "s" },
        .0.iter().map(|v| format!("  {v}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<Violation>),
}

struct Checker {
    found: Vec<Violation>,
}

impl Checker {
    fn fail(&mut self, path: &str, value: impl fmt::Display, rule: &str) {
        // A number whose plain form is long (1e-300 prints 300 digits) is written in
        // scientific notation.
        let mut value = value.to_string();
        if value.len() > 16
            && let Ok(x) = value.parse::<f64>()
        {
            value = format!("{x:e}");
        }
        self.found.push(Violation {
            path: path.to_string(),
            value,
            rule: rule.to_string(),
        });
    }

    /// Non-finite numbers are refused everywhere; returns whether `v` is finite.
    fn finite(&mut self, path: &str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.fail(path, v, "must be a finite number");
            false
        }
    }

    fn positive(&mut self, path: &str, v: f64) {
        if self.finite(path, v) && v <= 0.0 {
            self.fail(path, v, "must be > 0");
        }
    }

    fn non_negative(&mut self, path: &str, v: f64) {
        if self.finite(path, v) && v < 0.0 {
            self.fail(path, v, "must be >= 0");
        }
    }

    /// lo < v <= hi
    fn in_open_closed(&mut self, path: &str, v: f64, lo: f64, hi: f64) {
        if self.finite(path, v) && !(v > lo && v <= hi) {
            self.fail(path, v, &format!("must be in ({lo}, {hi}]"));
        }
    }

    /// lo < v < hi
    fn in_open(&mut self, path: &str, v: f64, lo: f64, hi: f64) {
        if self.finite(path, v) && !(v > lo && v < hi) {
            self.fail(path, v, &format!("must be in ({lo}, {hi})"));
        }
    }

    fn material(&mut self, path: &str, m: &Material) {
        self.positive(&format!("{path}.density"), m.density);
        if m.density.is_finite() && m.density > MAX_DENSITY {
            self.fail(
                &format!("{path}.density"),
                m.density,
                &format!("must be at most {MAX_DENSITY:e} kg/m^3: denser than any solid (osmium: 22590 kg/m^3)"),
            );
        }
        self.in_open(&format!("{path}.poisson_ratio"), m.poisson_ratio, -1.0, 0.5);
        let g = m.shear_modulus;
        if self.finite(&format!("{path}.shear_modulus"), g) && g < MIN_SHEAR_MODULUS {
            self.fail(
                &format!("{path}.shear_modulus"),
                g,
                &format!("must be at least {MIN_SHEAR_MODULUS:e} Pa: softer, a seed under its own weight alone overlaps by more than 2 % of its radius (Hertz) and a bed far more, beyond the small-overlap contact law"),
            );
        }
    }

    fn pair(&mut self, path: &str, p: &PairCoefficients) {
        self.in_open_closed(&format!("{path}.restitution"), p.restitution, 0.0, 1.0);
        self.non_negative(&format!("{path}.static_friction"), p.static_friction);
        self.non_negative(&format!("{path}.rolling_friction"), p.rolling_friction);
    }

    fn size(&mut self, path: &str, s: &SizeDistribution) {
        self.positive(&format!("{path}.mean"), s.mean);
        self.non_negative(&format!("{path}.std"), s.std);
        self.positive(&format!("{path}.min"), s.min);
        self.positive(&format!("{path}.max"), s.max);
        if s.min.is_finite() && s.max.is_finite() && s.mean.is_finite() {
            if s.min > s.mean {
                self.fail(
                    &format!("{path}.min"),
                    s.min,
                    &format!("must be <= mean ({})", s.mean),
                );
            }
            if s.max < s.mean {
                self.fail(
                    &format!("{path}.max"),
                    s.max,
                    &format!("must be >= mean ({})", s.mean),
                );
            }
        }
    }
}

/// Most steps a run may take, simulated time / time step: a config beyond it (moduli or
/// times that would make the run practically unbounded) is refused before any step. The
/// paper's tall rig takes ~6e5 steps at most.
pub const MAX_STEPS: f64 = 1.0e8;

/// Softest material a config may use, Pa. Under the weight of N seeds (radius 2 mm,
/// 878 kg/m^3) the Hertz overlap is delta/R = (N rho pi R g / E*)^(2/3): at G = 1e4 Pa
/// (E* ~ 1.4e4 Pa) one seed's own weight already overlaps it by 2.4 % of its radius, and
/// a bed's depth multiplies that. The paper's seed: G = 1.66e6 Pa, 1.7 % under 100 seeds.
/// (Fuzzing found 1e-300 Pa accepted, with an infinite time step.)
pub const MIN_SHEAR_MODULUS: f64 = 1.0e4;

/// Largest rig dimension, m: positions are f32 (24-bit mantissa), so 10 m from the origin
/// they resolve 1 um, a tenth of a typical seed overlap (~1e-5 m).
pub const MAX_RIG_LENGTH: f64 = 10.0;

/// Fastest cylinder lift, m/s.
pub const MAX_LIFT_SPEED: f64 = 10.0;

/// Strongest gravity, m/s^2 (100 g).
pub const MAX_GRAVITY: f64 = 981.0;

/// Densest material a config may use, kg/m^3 (osmium, the densest element: 22590).
pub const MAX_DENSITY: f64 = 3.0e4;

/// Longest time step a scene may take, s: at 1 m/s (a seed dropped 5 cm) a seed moves
/// 1 mm per step, a quarter of its size. The paper's seed: 1.9e-5 s.
pub const MAX_TIME_STEP: f64 = 1.0e-3;

/// Most spheres a scene may hold (seeds x spheres per seed). The GPU pipeline keeps about
/// 1 kB per sphere (positions, a 56-partner neighbour list, two 24-entry spring tables),
/// so this is about 4 GB of state; the paper's scene has 7000 spheres.
pub const MAX_SPHERES: u64 = 4_000_000;

/// Check every rule; all violations are returned together.
pub fn validate(s: &SceneFile) -> Result<(), ConfigError> {
    let mut c = Checker {
        found: model_rules(s),
    };
    // Each calibration factor's range must lie within what its parameter allows: the
    // model's own rules, checked at low and at high, before the first run.
    for (i, f) in s.calibration.factors.iter().enumerate() {
        if !(CALIBRATABLE_PARAMETERS.contains(&f.parameter.as_str())
            && f.low.is_finite()
            && f.high.is_finite())
        {
            continue;
        }
        for (end, v) in [("low", f.low), ("high", f.high)] {
            let mut probe = s.clone();
            if let Some(p) = super::parameter_mut(&mut probe, &f.parameter) {
                *p = v;
            }
            for bad in model_rules(&probe) {
                if bad.path == f.parameter {
                    c.fail(
                        &format!("calibration.factors[{i}].{end}"),
                        v,
                        &format!(
                            "outside what {} allows ({}): every run of the calibration would be refused",
                            f.parameter, bad.rule
                        ),
                    );
                }
            }
        }
    }
    calibration_responses(s, &mut c);
    meter_rules::meter_rules(s, &mut c);
    if c.found.is_empty() {
        Ok(())
    } else {
        Err(ConfigError::Invalid(c.found))
    }
}

/// The responses a calibration targets, and the bulk-density rig it may run for one: that
/// rig must pass every rig rule with this config's model, reported under its own path.
fn calibration_responses(s: &SceneFile, c: &mut Checker) {
    let cal = &s.calibration;
    let names = || {
        format!(
            "[{}]",
            cal.responses
                .iter()
                .map(|r| format!("{:?}", r.name()))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    if cal.responses.is_empty() {
        c.fail(
            "calibration.responses",
            "[]",
            "needs at least one response (\"repose_angle\", \"bulk_density\")",
        );
    }
    for (i, r) in cal.responses.iter().enumerate() {
        if cal.responses[..i].contains(r) {
            c.fail(
                "calibration.responses",
                names(),
                &format!("{:?} is listed twice", r.name()),
            );
        }
    }
    if !(1..=super::MAX_CCD_REPLICATES).contains(&cal.max_ccd_replicates) {
        c.fail(
            "calibration.max_ccd_replicates",
            cal.max_ccd_replicates,
            &format!(
                "must be in 1..={} (1: the design is run once)",
                super::MAX_CCD_REPLICATES
            ),
        );
    }
    let Some(rig) = &cal.bulk_density_rig else {
        return;
    };
    if !cal.responses.contains(&super::ResponseKind::BulkDensity) {
        c.fail(
            "calibration.bulk_density_rig",
            "(given)",
            &format!(
                "is only run when calibration.responses contains \"bulk_density\" (it is {})",
                names()
            ),
        );
    }
    if rig.test != super::RigTest::BulkDensity {
        c.fail(
            "calibration.bulk_density_rig.test",
            format!("{:?}", rig.test.name()),
            "must be \"bulk_density\": this rig measures the bulk-density response",
        );
    }
    let mut probe = s.clone();
    probe.rig = rig.clone();
    probe.calibration.bulk_density_rig = None;
    for v in model_rules(&probe) {
        if let Some(rest) = v.path.strip_prefix("rig.") {
            c.found.push(Violation {
                path: format!("calibration.bulk_density_rig.{rest}"),
                ..v
            });
        }
    }
}
