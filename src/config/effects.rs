//! The named, switchable effects of the model (`[effects.*]` in a scene file): the clump
//! resolution and how a template is matched, the size spread, the rolling-resistance form
//! and cohesion. Each is a part `diagnose` can switch on or refit.

use serde::{Deserialize, Serialize};

/// What a clump template is matched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ShapeMatch {
    /// The elliptical cylinder's extents and volume at the particle density.
    Extents,
    /// Scaled so the mean seed weighs the measured 1000-seed weight / 1000 (at the
    /// particle density): the seed's mass is right, its size too large.
    MeasuredMass,
    /// The extents kept, and the clump's density set so that the mean seed weighs the
    /// measured 1000-seed weight / 1000: what DEM users do when a clump underfills the
    /// real particle. Size and mass right; the density is an effective one (the 5-sphere
    /// ginseng template: 1108 kg/m^3 for the measured 878).
    MeasuredMassDensity,
}

impl ShapeMatch {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            ShapeMatch::Extents => "extents",
            ShapeMatch::MeasuredMass => "measured_mass",
            ShapeMatch::MeasuredMassDensity => "measured_mass_density",
        }
    }
}

/// How a clump's spheres are laid out in the seed's elliptical cylinder.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ShapeLayout {
    /// Spheres of radius T/2 in the mid-plane on the inset ellipse (axis points, centre,
    /// then an even ring): the extents are exact, the rim rounded, so the volume stays
    /// ~22-33 % short whatever the count.
    #[default]
    Ring,
    /// Greedy inscribed-sphere fill: sphere by sphere (in mirror-symmetric sets), the
    /// inscribed sphere that covers the most of the seed's still uncovered volume, radii
    /// at least T/6. Every sphere lies inside the seed; more spheres fill the rim's
    /// corners, so the volume error and surface deviation shrink with the count, and the
    /// smallest sphere (the time step) with them.
    Inscribed,
}

impl ShapeLayout {
    fn is_default(&self) -> bool {
        *self == ShapeLayout::Ring
    }

    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            ShapeLayout::Ring => "ring",
            ShapeLayout::Inscribed => "inscribed",
        }
    }
}

/// Effect `shape`: clump resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ShapeEffect {
    /// Spheres per seed clump, >= 1 (1 = volume-equivalent sphere).
    pub spheres_per_seed: u32,
    /// What the template matches.
    #[serde(rename = "match")]
    pub match_: ShapeMatch,
    /// How the spheres are laid out (default `ring`).
    #[serde(default, skip_serializing_if = "ShapeLayout::is_default")]
    pub layout: ShapeLayout,
}

/// Effect `size_distribution`: the measured size spread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SizeDistributionEffect {
    /// Off: every seed has the mean size.
    pub enabled: bool,
    /// Scale on Table 1's standard deviations, >= 0.
    pub std_scale: f64,
}

/// Rolling friction law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RollingModel {
    /// EDEM's standard rolling friction: torque mu_r F_n R against the relative rotation.
    ConstantDirectionalTorque,
    /// Elastic-plastic spring-dashpot (Ai et al. 2011, type C, as LIGGGHTS's `epsd2`): a
    /// rolling spring of stiffness S_t R^2 whose torque is remembered per contact and
    /// capped at mu_r F_n R, and with `viscous_damping` > 0 the type-C rolling dashpot
    /// beside it while the spring is below its cap. The torque of a resting contact stays
    /// put instead of reversing at every step (see src/physics/contact.rs).
    ElasticPlasticSpringDashpot,
}

impl RollingModel {
    /// The name used in configs.
    pub fn name(self) -> &'static str {
        match self {
            RollingModel::ConstantDirectionalTorque => "constant_directional_torque",
            RollingModel::ElasticPlasticSpringDashpot => "elastic_plastic_spring_dashpot",
        }
    }
}

/// Radius used in the rolling torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum RollingRadius {
    /// EDEM: distance from the particle's centre of mass to the contact point.
    ContactDistance,
    /// R1 R2 / (R1 + R2).
    EffectiveRadius,
}

/// Effect `rolling_friction`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RollingFrictionEffect {
    /// Off: no rolling torque at all.
    pub enabled: bool,
    /// The law.
    pub model: RollingModel,
    /// The radius in the torque.
    pub radius: RollingRadius,
    /// Keep the torque's component along the contact normal, so that it also resists the
    /// bodies' relative spin about the normal: `true` (default) is EDEM's CDT, a torque
    /// against the whole relative rotation; `false` is LIGGGHTS 3.8's CDT default, which
    /// removes that (torsion) part and resists rolling alone.
    #[serde(default = "yes", skip_serializing_if = "is_true")]
    pub torsion: bool,
    /// The rolling dashpot's damping ratio eta_r (Ai et al. 2011 type C; LIGGGHTS's
    /// `coefficientRollingViscousDamping`), 0-1, EPSD only: a torque -C_r w_r with
    /// C_r = 2 eta_r sqrt(I_r k_r) while the rolling spring is below its cap, none at full
    /// mobilisation. Default 0: the spring alone (`epsd2`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub viscous_damping: f64,
}

/// Whether an optional number is at its default 0 (not serialised then, so that configs
/// written before the option keep their identity).
pub(super) fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn yes() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Cohesion law.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CohesionLaw {
    /// Simplified JKR (EDEM's "linear cohesion"): an attractive normal force
    /// F_c = k A with A = pi delta R* the Hertz contact area (a^2 = R* delta), acting while
    /// the spheres overlap.
    #[default]
    LinearJkr,
}

/// Effect `cohesion`: the liquid bridges of moist seeds (the sprouted seeds hold 45 %
/// water), seed against seed, and with `walls` seed against the aluminium too.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CohesionEffect {
    /// Off: no attraction.
    pub enabled: bool,
    /// The law.
    #[serde(default)]
    pub law: CohesionLaw,
    /// Cohesion energy density k, J/m^3 (>= 0); the force is k times the contact area.
    pub energy_density: f64,
    /// The same attraction between seeds and walls (moist seeds sticking to the
    /// aluminium; R* is then the sphere's radius). Default false: seed against seed only.
    #[serde(default, skip_serializing_if = "is_false")]
    pub walls: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for CohesionEffect {
    fn default() -> Self {
        CohesionEffect {
            enabled: false,
            law: CohesionLaw::LinearJkr,
            energy_density: 0.0,
            walls: false,
        }
    }
}

/// The effects `gpudem diagnose` can add to or switch in a model: each names one part of
/// [`Effects`] (or of the interactions) and what it does is in `diagnose::effects`. The
/// registry is this enum, so a new effect must be handled wherever effects are matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum EffectKind {
    /// Cohesion of moist seeds, `effects.cohesion.energy_density` (J/m^3).
    Cohesion,
    /// The measured size spread, `effects.size_distribution.std_scale`.
    SizeDistribution,
    /// Seed-aluminium static and rolling friction scaled apart from seed-seed.
    WallFriction,
    /// Clump resolution, `effects.shape.spheres_per_seed` (discrete).
    Shape,
    /// The template's mass rule, `effects.shape.match` (discrete).
    ParticleMass,
    /// The rolling torque's radius, `effects.rolling_friction.radius` (discrete).
    RollingModel,
    /// The rolling law, `effects.rolling_friction.model` (discrete).
    RollingLaw,
    /// A finer clump: more spheres in the inscribed layout (discrete).
    ShapeFine,
    /// The EPSD law's rolling dashpot, `effects.rolling_friction.viscous_damping`.
    RollingDamping,
}

impl EffectKind {
    /// Every effect, in report order.
    pub const ALL: [EffectKind; 9] = [
        EffectKind::Cohesion,
        EffectKind::SizeDistribution,
        EffectKind::WallFriction,
        EffectKind::Shape,
        EffectKind::ShapeFine,
        EffectKind::ParticleMass,
        EffectKind::RollingModel,
        EffectKind::RollingLaw,
        EffectKind::RollingDamping,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            EffectKind::Cohesion => "cohesion",
            EffectKind::SizeDistribution => "size_distribution",
            EffectKind::WallFriction => "wall_friction",
            EffectKind::Shape => "shape",
            EffectKind::ParticleMass => "particle_mass",
            EffectKind::RollingModel => "rolling_model",
            EffectKind::RollingLaw => "rolling_law",
            EffectKind::ShapeFine => "shape_fine",
            EffectKind::RollingDamping => "rolling_damping",
        }
    }

    /// The effect called `name`, if any.
    pub fn from_name(name: &str) -> Option<EffectKind> {
        EffectKind::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// Named, switchable parts of the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    /// Clump resolution.
    pub shape: ShapeEffect,
    /// Size spread.
    pub size_distribution: SizeDistributionEffect,
    /// Rolling resistance.
    pub rolling_friction: RollingFrictionEffect,
    /// Cohesion of moist seeds (absent in a config: off).
    #[serde(default)]
    pub cohesion: CohesionEffect,
}
