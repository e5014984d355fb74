//! The optimisation's spec (`gpudem optimize --spec FILE`): the factors (config paths with
//! ranges) and the objectives over a scene's result keys in the Derringer-Suich form,
//! parsed and checked like every config (each refusal names the field, the value and the
//! rule).
//!
//! ```toml
//! [[factors]]
//! path = "geometry.meshes.wheel.motion.rpm"   # any numeric field of the scene
//! low = 20.0
//! high = 40.0
//!
//! [[objectives]]
//! response = "qualified_index_percent"
//! goal = "maximize"        # maximize | minimize | target | in_range
//! low = 80.0               # d = 0 at or below
//! high = 95.0              # d = 1 at or above
//! importance = 3           # Design-Expert's 1-5
//! ```

use crate::config::{Config, ConfigError, Violation};
use crate::doe::optimize::Goal;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Most factors an optimisation varies (the Halton start and the candidate set stay
/// space-filling up to here).
pub const MAX_FACTORS: usize = 6;

/// One factor: a numeric field of the scene by its dotted path, over a range in its own
/// units. `meter.*` dimensions regenerate the meter's STL files per design point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FactorSpec {
    /// Dotted path of the field (`geometry.meshes.wheel.motion.rpm`, `meter.cell_depth`,
    /// `meter.factory.count`, ...), as `gpudem run --set` takes it.
    pub path: String,
    /// Lower end of the range, the field's units.
    pub low: f64,
    /// Upper end, the field's units (> low).
    pub high: f64,
    /// Round each value to a whole number (a count: cells, seeds); default false.
    #[serde(default)]
    pub integer: bool,
}

/// The goal of an objective (Derringer & Suich 1980).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GoalKind {
    /// d rises from 0 at `low` to 1 at `high`.
    Maximize,
    /// d falls from 1 at `low` to 0 at `high`.
    Minimize,
    /// d rises from 0 at `low` to 1 at `target`, falls to 0 at `high`.
    Target,
    /// d = 1 inside [`low`, `high`], 0 outside.
    InRange,
}

/// One objective over a result key of the scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectiveSpec {
    /// The result key (a seed meter's `qualified_index_percent`, `multiple_index_percent`,
    /// `missing_index_percent`, `spacing_cv_percent`, `seeds_crushed`; a rig's
    /// `repose_angle_deg`, `bulk_density_kg_m3`).
    pub response: String,
    /// The goal.
    pub goal: GoalKind,
    /// The lower limit L, the response's units.
    pub low: f64,
    /// The upper limit U (> L).
    pub high: f64,
    /// The target T of a `target` goal, L <= T <= U.
    #[serde(default)]
    pub target: Option<f64>,
    /// Importance r (1-5): D = (prod d_i^r_i)^(1/sum r_i). Default 1.
    #[serde(default = "one")]
    pub importance: f64,
    /// Shape exponent of d between its limits (Design-Expert's 0.1-10). Default 1.
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

/// The spec file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OptimizeSpec {
    /// The factors, 1 to [`MAX_FACTORS`].
    pub factors: Vec<FactorSpec>,
    /// The objectives, at least one.
    pub objectives: Vec<ObjectiveSpec>,
    /// Runs at the box's centre that measure the scene's run noise (>= 3: 2 dof at the
    /// least). Default 4.
    #[serde(default = "centre_runs")]
    pub centre_runs: u32,
    /// Replicates of each design point; default: from the measured run noise (each
    /// objective's standard error at a point no larger than a quarter of its span U - L),
    /// 1 to 4.
    #[serde(default)]
    pub replicates: Option<u32>,
    /// Runs at the optimum that verify it (fresh seeds). Default 3.
    #[serde(default = "verification_runs")]
    pub verification_runs: u32,
}

fn centre_runs() -> u32 {
    4
}

fn verification_runs() -> u32 {
    3
}

/// The result keys a scene's runs give: a seed meter's, or a rig's.
pub fn response_keys(cfg: &Config) -> Vec<&'static str> {
    if cfg.scene().meter.is_some() {
        crate::calibrate::runner::METER_RESPONSES
            .iter()
            .copied()
            .chain(std::iter::once(crate::calibrate::runner::SEEDS_CRUSHED))
            .collect()
    } else {
        vec!["repose_angle_deg", "bulk_density_kg_m3"]
    }
}

fn violation(path: String, value: impl ToString, rule: impl Into<String>) -> Violation {
    Violation {
        path,
        value: value.to_string(),
        rule: rule.into(),
    }
}

impl ObjectiveSpec {
    /// The Derringer-Suich goal.
    pub fn goal(&self) -> Goal {
        match self.goal {
            GoalKind::Maximize => Goal::Maximize {
                low: self.low,
                high: self.high,
                weight: self.weight,
            },
            GoalKind::Minimize => Goal::Minimize {
                low: self.low,
                high: self.high,
                weight: self.weight,
            },
            GoalKind::Target => Goal::Target {
                target: self.target.unwrap_or(0.5 * (self.low + self.high)),
                low: self.low,
                high: self.high,
                weight_low: self.weight,
                weight_high: self.weight,
            },
            GoalKind::InRange => Goal::InRange {
                low: self.low,
                high: self.high,
            },
        }
    }
}

/// Whether a field of the scene (a dotted path) is one of the meter's dimensions, which
/// its generated STL files depend on (`meter.*` but the factory's fill and the run's
/// counting settings).
pub fn is_geometry_path(path: &str) -> bool {
    path.starts_with("meter.") && !path.starts_with("meter.factory.")
}

impl FactorSpec {
    /// The factor's actual value at coded `c` in [-1, 1] (rounded for an integer factor).
    pub fn actual(&self, c: f64) -> f64 {
        let v = crate::doe::design::coded_to_actual(c, self.low, self.high);
        if self.integer { v.round() } else { v }
    }

    /// Whether the factor changes the meter's generated geometry.
    pub fn is_geometry(&self) -> bool {
        is_geometry_path(&self.path)
    }
}

impl OptimizeSpec {
    /// Read and check `path` against `scene` (every refusal at once).
    pub fn load(path: &Path, scene: &Config) -> Result<OptimizeSpec, ConfigError> {
        let text = crate::util::read_text_bounded(
            path,
            crate::util::limits::CONFIG_BYTES,
            "optimisation spec",
        )
        .map_err(|e| ConfigError::Io {
            path: path.display().to_string(),
            message: e.reason(),
        })?;
        Self::parse(&text, &path.display().to_string(), scene)
    }

    /// Parse and check `text` (from `source`) against `scene`.
    pub fn parse(text: &str, source: &str, scene: &Config) -> Result<OptimizeSpec, ConfigError> {
        let spec: OptimizeSpec = toml::from_str(text).map_err(|e| ConfigError::Parse {
            source_name: source.to_string(),
            message: e.to_string(),
        })?;
        spec.check(scene)?;
        Ok(spec)
    }

    /// The rules: factor ranges, paths the scene has and accepts at both ends (a geometry
    /// factor at every corner of the box must pass the meter's rules, before any run),
    /// objectives on the scene's result keys with consistent limits.
    pub fn check(&self, scene: &Config) -> Result<(), ConfigError> {
        let mut v = Vec::new();
        let n = self.factors.len();
        if n == 0 || n > MAX_FACTORS {
            v.push(violation(
                "factors".into(),
                n,
                format!("give 1 to {MAX_FACTORS} [[factors]]"),
            ));
        }
        for (i, f) in self.factors.iter().enumerate() {
            let p = |field: &str| format!("factors[{i}].{field}");
            if !(f.low.is_finite() && f.high.is_finite() && f.low < f.high) {
                v.push(violation(
                    p("high"),
                    f.high,
                    format!("must be a number above low ({})", f.low),
                ));
            }
            if self.factors[..i].iter().any(|g| g.path == f.path) {
                v.push(violation(p("path"), &f.path, "the same path twice"));
            }
            if f.integer && (f.low.fract() != 0.0 || f.high.fract() != 0.0) {
                v.push(violation(
                    p("low"),
                    f.low,
                    "an integer factor's low and high are whole numbers",
                ));
            }
            if matches!(
                f.path.as_str(),
                "simulation.seed" | "meter.wheel" | "meter.housing" | "name"
            ) {
                v.push(violation(
                    p("path"),
                    &f.path,
                    "not a design factor (the seed is the replicate's)",
                ));
            }
        }
        if self.objectives.is_empty() {
            v.push(violation(
                "objectives".into(),
                0,
                "give at least one [[objectives]]",
            ));
        }
        let keys = response_keys(scene);
        for (i, o) in self.objectives.iter().enumerate() {
            let p = |field: &str| format!("objectives[{i}].{field}");
            if !keys.contains(&o.response.as_str()) {
                v.push(violation(
                    p("response"),
                    &o.response,
                    format!("not a result key of this scene ({})", keys.join(", ")),
                ));
            }
            if self.objectives[..i]
                .iter()
                .any(|g| g.response == o.response)
            {
                v.push(violation(
                    p("response"),
                    &o.response,
                    "the same response twice",
                ));
            }
            if !(o.low.is_finite() && o.high.is_finite() && o.low < o.high) {
                v.push(violation(
                    p("high"),
                    o.high,
                    format!("must be a number above low ({})", o.low),
                ));
            }
            match (o.goal, o.target) {
                (GoalKind::Target, None) => v.push(violation(
                    p("target"),
                    "none",
                    "a target goal needs a target",
                )),
                (GoalKind::Target, Some(t)) if !(t >= o.low && t <= o.high) => v.push(violation(
                    p("target"),
                    t,
                    format!("must lie within [low, high] = [{}, {}]", o.low, o.high),
                )),
                (GoalKind::Target, _) => {}
                (_, Some(t)) => v.push(violation(
                    p("target"),
                    t,
                    "only a target goal takes a target",
                )),
                _ => {}
            }
            if !(1.0..=5.0).contains(&o.importance) {
                v.push(violation(
                    p("importance"),
                    o.importance,
                    "must be 1 to 5 (Design-Expert's importances)",
                ));
            }
            if !(0.1..=10.0).contains(&o.weight) {
                v.push(violation(p("weight"), o.weight, "must be 0.1 to 10"));
            }
        }
        if self.centre_runs < 3 || self.centre_runs > 16 {
            v.push(violation(
                "centre_runs".into(),
                self.centre_runs,
                "must be 3 to 16 (the run noise needs 2 dof at the least)",
            ));
        }
        if let Some(r) = self.replicates.filter(|r| *r == 0 || *r > 8) {
            v.push(violation("replicates".into(), r, "must be 1 to 8"));
        }
        if self.verification_runs < 3 || self.verification_runs > 32 {
            v.push(violation(
                "verification_runs".into(),
                self.verification_runs,
                "must be 3 to 32",
            ));
        }
        if !v.is_empty() {
            return Err(ConfigError::Invalid(v));
        }
        // Every corner of the box (and its centre) must be a scene the rules accept: a
        // geometry factor outside the generator's rules is refused before any run.
        let corners = 1usize << n;
        for c in 0..corners {
            let coded: Vec<f64> = (0..n)
                .map(|k| if c >> k & 1 == 1 { 1.0 } else { -1.0 })
                .collect();
            if let Err(e) = self.config_at(scene, &coded) {
                let at: Vec<String> = self
                    .factors
                    .iter()
                    .zip(&coded)
                    .map(|(f, c)| format!("{}={}", f.path, f.actual(*c)))
                    .collect();
                return Err(ConfigError::Invalid(match e {
                    ConfigError::Invalid(list) => list
                        .into_iter()
                        .map(|mut x| {
                            x.rule = format!(
                                "{} (at the corner of the factor box {})",
                                x.rule,
                                at.join(", ")
                            );
                            x
                        })
                        .collect(),
                    other => vec![violation(
                        "factors".into(),
                        at.join(", "),
                        other.to_string(),
                    )],
                }));
            }
        }
        Ok(())
    }

    /// The scene at coded `u` (the factors set; the geometry not yet regenerated).
    pub fn config_at(&self, scene: &Config, u: &[f64]) -> Result<Config, ConfigError> {
        // A model parameter by its own path (a mesh's by name:
        // `geometry.meshes.wheel.motion.rpm`), any other field as `run --set` takes it.
        let mut sets = Vec::new();
        let mut cfg = scene.clone();
        for (f, c) in self.factors.iter().zip(u) {
            if scene.parameter(&f.path).is_some() {
                cfg = cfg.with_model_parameter(&f.path, f.actual(*c))?;
            } else {
                sets.push(format!("{}={}", f.path, f.actual(*c)));
            }
        }
        let cfg = cfg.with_settings(&sets)?;
        if self.factors.iter().any(FactorSpec::is_geometry) {
            // The generator's own rules (a frame, a wheel mesh) at this point.
            crate::scene::meter::geometry_files(&cfg)
                .map_err(|e| ConfigError::Invalid(vec![violation("meter".into(), "", e)]))?;
        }
        Ok(cfg)
    }

    /// Whether any factor changes the meter's geometry.
    pub fn changes_geometry(&self) -> bool {
        self.factors.iter().any(FactorSpec::is_geometry)
    }
}
