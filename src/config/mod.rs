//! Scene configuration: TOML, parsed with serde (unknown fields rejected), then validated.
//!
//! Every number is SI (m, kg, s, Pa, kg/m^3) unless its key ends in `_deg`. Parsing and
//! validation are separate: [`SceneFile`] mirrors the file, [`Config::from_toml_str`]
//! checks every field and returns a [`Config`] only when all rules hold, otherwise every
//! broken rule as a [`ConfigError`] naming the field path, the value and the rule.

mod effects;
mod loaded;
mod meter;
pub mod reference;
mod validate;

use serde::{Deserialize, Serialize};
use std::path::Path;

pub use effects::*;
use loaded::parameter_mut;
pub use loaded::{CALIBRATABLE_PARAMETERS, CONFIG_HASH_VERSION, Config};
pub use meter::{DEFAULT_STRIKE_OFF_ANGLE_DEG, DEFAULT_STRIKE_OFF_RISE, Meter, MeterFactory};
pub use validate::{ConfigError, Violation};

/// The paper's full scene, embedded so that `gpudem` runs without any file.
pub const GINSENG_REPOSE_TOML: &str = include_str!("../../configs/ginseng_repose.toml");

/// The whole scene file, as written in TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SceneFile {
    /// Human-readable scene name, used in reports.
    pub name: String,
    /// Time stepping, gravity and stop criteria.
    pub simulation: Simulation,
    /// Bulk materials by name (`seed`, `aluminium`).
    pub materials: Materials,
    /// Pairwise contact coefficients.
    pub interactions: Interactions,
    /// Seed size distribution (Table 1).
    pub particles: Particles,
    /// Named, switchable model effects.
    pub effects: Effects,
    /// Contact law options.
    pub contact: Contact,
    /// The lifting-cylinder rig.
    pub rig: Rig,
    /// Measured values of the physical seeds (targets and checks, not model inputs).
    pub measured: Measured,
    /// Calibration factors and their ranges.
    pub calibration: Calibration,
    /// How the pile is measured.
    pub measurement: Measurement,
    /// Extra walls of the scene: triangle meshes (none by default).
    #[serde(default, skip_serializing_if = "Geometry::is_empty")]
    pub geometry: Geometry,
    /// A seed-metering device (`[meter]`): when present, `gpudem run` and `doe run` run
    /// the meter, not the `[rig]` (which stays the test the seeds were calibrated by).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub meter: Option<Meter>,
}

/// Extra walls of a scene.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// Mesh walls (`[[geometry.meshes]]`), on the CPU reference.
    #[serde(default)]
    pub meshes: Vec<MeshSpec>,
}

impl Geometry {
    /// No extra walls (kept out of the config's canonical form, so configs without any
    /// keep their identity).
    pub fn is_empty(&self) -> bool {
        self.meshes.is_empty()
    }
}

/// One mesh wall of `[[geometry.meshes]]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshSpec {
    /// Name, unique in the scene (messages, motion factors later).
    pub name: String,
    /// The STL file, relative to the config file's folder (or absolute).
    pub file: String,
    /// Unit of its coordinates: "m" or "mm".
    pub units: MeshUnits,
    /// Its material: `aluminium` (the seed's coefficients against it are
    /// `interactions.seed_aluminium`) or the name of a `[materials.NAME]` with
    /// `[interactions.seed_NAME]`.
    pub material: String,
    /// Scale factor after the units (default 1).
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub scale: f64,
    /// Rotations about x, then y, then z, degrees (default none).
    #[serde(default, skip_serializing_if = "is_zero3")]
    pub rotate_deg: [f64; 3],
    /// Translation after the rotation, m (default none).
    #[serde(default, skip_serializing_if = "is_zero3")]
    pub translate: [f64; 3],
    /// Prescribed motion (default: fixed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionSpec>,
    /// A compliant wall's yield force, N (default: none, a rigid wall): the elastic
    /// normal force of a sphere's contact with this mesh stops growing at this value, as
    /// a brush's bristles bend or a foam liner gives way, and a sphere driven harder
    /// presses on into it against that force (it springs back as the sphere leaves). The
    /// overlap the contact law sees is capped at Hertz's overlap for this force,
    /// (3 F / (4 E* sqrt R))^(2/3), so the tangential and rolling parts follow it. A
    /// seed wedged between a prescribed wheel and a rigid edge is squeezed without bound;
    /// against a wall yielding at F, by about F per contact at most.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yield_force: Option<f64>,
}

fn one() -> f64 {
    1.0
}

fn is_one(v: &f64) -> bool {
    *v == 1.0
}

fn is_zero3(v: &[f64; 3]) -> bool {
    v.iter().all(|x| *x == 0.0)
}

/// A mesh's prescribed rigid motion, from `start` to `stop` (s; at rest before and after).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum MotionSpec {
    /// Constant velocity.
    Translate {
        /// Velocity, m/s.
        velocity: [f64; 3],
        /// Start, s (default 0).
        #[serde(default)]
        start: f64,
        /// Stop, s (default: never).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stop: Option<f64>,
    },
    /// Constant rotation about the line through `center` along `axis`.
    Rotate {
        /// Axis direction (any length but zero), right-handed.
        axis: [f64; 3],
        /// A point of the axis, m.
        center: [f64; 3],
        /// Revolutions per minute.
        rpm: f64,
        /// Start, s (default 0).
        #[serde(default)]
        start: f64,
        /// Stop, s (default: never).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        stop: Option<f64>,
    },
}

/// Time stepping, gravity and stop criteria.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Simulation {
    /// Seed of every random choice of a run (sizes, insertion, orientation).
    pub seed: u64,
    /// Gravitational acceleration, m/s^2, z up.
    pub gravity: [f64; 3],
    /// Time step as a fraction of the Rayleigh time of the smallest sphere, in (0, 1].
    /// EDEM advises 0.2-0.4; the default 0.2 is the conservative end.
    pub time_step_rayleigh_fraction: f64,
    /// Hard limit on simulated time, s.
    pub max_time: f64,
    /// At-rest criterion: mean translational kinetic energy per seed below this, J.
    /// (Rotation is left out: under CDT rolling friction a resting seed's angular
    /// velocity reverses every step by mu_r F_n R dt / I, several rad/s under a deep bed's
    /// loads, which holds ~1e-9 J per seed of rotational energy in a bed whose seeds do not
    /// move; a seed that flows or rolls translates.)
    pub rest_kinetic_energy_per_seed: f64,
    /// Longest the fill may take to come to rest once its last seed is in, s (default
    /// [`DEFAULT_SETTLE_TIME`]). A fill still moving then ends the run, as not valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill_settle_time: Option<f64>,
    /// Longest the lift may take, s (default: twice the time the cylinder needs to rise
    /// by its own height and one seed length at the lift speed). A lift not done then
    /// ends the run, as not valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift_time: Option<f64>,
    /// Longest the pile may take to come to rest once the cylinder is gone, s (default
    /// [`DEFAULT_SETTLE_TIME`]). A pile still moving then ends the run, as not valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pile_settle_time: Option<f64>,
    /// Go on simulating the pile this long after it came to rest before measuring it, s
    /// (default 0: measure at rest). A fixed-time protocol such as LIGGGHTS's in
    /// benches/peers (lift 3.4 s, settle 1.5 s) measures its pile seconds later; a pile
    /// that still creeps then reads lower.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pile_hold_time: Option<f64>,
}

/// Default budget of the fill's and the pile's settling phases, s.
pub const DEFAULT_SETTLE_TIME: f64 = 3.0;

/// A bulk, isotropic elastic material.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// Mass density, kg/m^3.
    pub density: f64,
    /// Poisson's ratio, dimensionless, in (-1, 0.5).
    pub poisson_ratio: f64,
    /// Shear modulus G, Pa.
    pub shear_modulus: f64,
}

impl Material {
    /// Young's modulus E = 2 G (1 + nu), Pa (the paper's Eq. 3 solved for E).
    pub fn young_modulus(&self) -> f64 {
        2.0 * self.shear_modulus * (1.0 + self.poisson_ratio)
    }
}

/// The materials: the seeds, the rig's aluminium, and any other wall materials by name
/// (`[materials.NAME]`, for mesh walls: `geometry.meshes[k].material = "NAME"`, with the
/// seed's coefficients against it in `[interactions.seed_NAME]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Materials {
    /// The seeds.
    pub seed: Material,
    /// The plate and the cylinder.
    pub aluminium: Material,
    /// Other wall materials by name (each must be some mesh's material).
    #[serde(flatten)]
    pub walls: std::collections::BTreeMap<String, Material>,
}

/// Contact coefficients of one material pair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PairCoefficients {
    /// Coefficient of restitution e, in (0, 1].
    pub restitution: f64,
    /// Coulomb static friction coefficient mu_s, >= 0.
    pub static_friction: f64,
    /// Rolling friction coefficient mu_r, >= 0 (dimensionless, EDEM's definition).
    pub rolling_friction: f64,
}

/// The pairs: seed-seed, seed-aluminium, and the seed against each other wall material
/// (`[interactions.seed_NAME]` for `[materials.NAME]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Interactions {
    /// Seed against seed.
    pub seed_seed: PairCoefficients,
    /// Seed against the aluminium plate or cylinder.
    pub seed_aluminium: PairCoefficients,
    /// Seed against the other wall materials, keyed `seed_NAME`.
    #[serde(flatten)]
    pub walls: std::collections::BTreeMap<String, PairCoefficients>,
}

impl SceneFile {
    /// The material a mesh wall names and the seed's coefficients against it (aluminium:
    /// `interactions.seed_aluminium`; another `NAME`: `materials.NAME` and
    /// `interactions.seed_NAME`), or None where the config lacks either.
    pub fn wall_material(&self, name: &str) -> Option<(&Material, &PairCoefficients)> {
        if name == "aluminium" {
            return Some((&self.materials.aluminium, &self.interactions.seed_aluminium));
        }
        Some((
            self.materials.walls.get(name)?,
            self.interactions.walls.get(&format!("seed_{name}"))?,
        ))
    }
}

/// A truncated normal distribution of one dimension, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SizeDistribution {
    /// Mean, m.
    pub mean: f64,
    /// Standard deviation, m.
    pub std: f64,
    /// Smallest measured value (truncation), m.
    pub min: f64,
    /// Largest measured value (truncation), m.
    pub max: f64,
}

/// Seed size (Table 1): an elliptical cylinder, ellipse L x W extruded over T.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Particles {
    /// Length L (major axis of the ellipse), m.
    pub length: SizeDistribution,
    /// Width W (minor axis of the ellipse), m.
    pub width: SizeDistribution,
    /// Thickness T (extrusion), m.
    pub thickness: SizeDistribution,
}

/// Normal/tangential contact law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ContactLaw {
    /// EDEM's Hertz-Mindlin (no slip).
    HertzMindlin,
}

/// Contact law options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Contact {
    /// The law.
    pub law: ContactLaw,
    /// Clamp the damped normal force at zero (never attractive). EDEM does not.
    pub clamp_attractive_normal_force: bool,
    /// What the Coulomb limit mu_s |F_n| bounds (default: the spring and damping force,
    /// gpudem's form; not serialised when default, so config hashes keep their values).
    #[serde(default, skip_serializing_if = "TangentialLimit::is_default")]
    pub tangential_limit: TangentialLimit,
}

/// What the Coulomb limit of the tangential force bounds, and so when a contact slides.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum TangentialLimit {
    /// The tangential force, spring plus dashpot, is capped at mu_s |F_n| (gpudem's form
    /// since the start; the spring is then set back to match the capped force).
    #[default]
    SpringAndDamping,
    /// LIGGGHTS 3.8's `tangential_model history`: the contact slides when the spring alone
    /// exceeds mu_s |F_n|; the force is then the spring scaled onto the limit and the
    /// dashpot is dropped; below the limit it is spring plus dashpot.
    Spring,
}

impl TangentialLimit {
    fn is_default(&self) -> bool {
        *self == TangentialLimit::default()
    }
}

/// Dynamic particle factory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Factory {
    /// Seeds to generate.
    pub count: u32,
    /// Generation rate, seeds per second.
    pub rate: f64,
    /// Radius of the factory's region, m (default: the bore's radius less one seed size,
    /// or the bore in a bore too narrow for that: `scene::rig::default_region_radius`). A funnel's
    /// outlet: seeds start with their centres within this radius less their own
    /// bounding radius.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_radius: Option<f64>,
    /// Height of the region's bottom above the cylinder's rim, m (default 0.001): the
    /// funnel's drop height.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drop_height: Option<f64>,
    /// Start from this packing instead of pouring: a LAMMPS/LIGGGHTS text dump (`x y z
    /// radius` columns, SI units; `gpudem run` writes one with `measurement.dumps`), its
    /// path relative to the config file's folder. Every sphere becomes a one-sphere seed
    /// of its own radius at rest where the dump has it, all at once; the fill then settles
    /// and the test goes on as after a pour. For comparing codes from one packing: needs
    /// `effects.shape.spheres_per_seed = 1` (a dump holds centres, not clump orientations),
    /// no size distribution (the dump gives the sizes), and `count` equal to its spheres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub packing: Option<String>,
}

/// Which test a rig runs.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum RigTest {
    /// The paper's lifting-cylinder repose test: fill, lift, settle, the angle from
    /// pictures (and the bulk density of the fill by its height).
    #[default]
    LiftingCylinder,
    /// The bulk-density test (GB/T 3543's method): seeds poured from the factory (the
    /// funnel) into the cylinder (the container, which stays down) until it overflows,
    /// struck off level at the rim and weighed: mass of the seeds in the bore with their
    /// centre below the rim / the container's volume. No lift, no angle.
    BulkDensity,
}

impl RigTest {
    fn is_default(&self) -> bool {
        *self == RigTest::LiftingCylinder
    }

    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            RigTest::LiftingCylinder => "lifting_cylinder",
            RigTest::BulkDensity => "bulk_density",
        }
    }
}

/// The lifting-cylinder rig.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Rig {
    /// The test this rig runs (default `lifting_cylinder`).
    #[serde(default, skip_serializing_if = "RigTest::is_default")]
    pub test: RigTest,
    /// Inner diameter of the cylinder, m.
    pub cylinder_inner_diameter: f64,
    /// Height of the cylinder, m.
    pub cylinder_height: f64,
    /// Wall thickness of the cylinder, m.
    pub cylinder_wall_thickness: f64,
    /// Lift speed, m/s.
    pub lift_speed: f64,
    /// Side of the square plate, m.
    pub plate_size: f64,
    /// The cylinder as a triangle mesh (an STL) instead of the analytic tube: lifted in the
    /// same way; the `cylinder_*` dimensions above must describe it (they define the
    /// measurement volume, and the mesh's bounds are checked against them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cylinder_mesh: Option<MeshFile>,
    /// Particle factory.
    pub factory: Factory,
}

/// A mesh file of a config: an STL, its path relative to the config file's folder (or
/// absolute), and the unit of its coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshFile {
    /// The STL file (ASCII or binary).
    pub file: String,
    /// Unit of its coordinates: "m" or "mm".
    pub units: MeshUnits,
}

/// Unit of a mesh file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub enum MeshUnits {
    /// Metres.
    #[serde(rename = "m")]
    Metre,
    /// Millimetres.
    #[serde(rename = "mm")]
    Millimetre,
}

/// Measured values of the physical seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Measured {
    /// Angle of repose, degrees.
    pub repose_angle_deg: f64,
    /// Bulk density, kg/m^3.
    pub bulk_density: f64,
    /// Particle density, kg/m^3.
    pub particle_density: f64,
    /// Mass of 1000 seeds, kg.
    pub thousand_seed_weight: f64,
    /// Its standard deviation, kg.
    pub thousand_seed_weight_std: f64,
    /// Water mass fraction, in [0, 1).
    pub moisture_content: f64,
    /// Poisson's ratio.
    pub poisson_ratio: f64,
    /// Elastic (Young's) modulus, Pa.
    pub elastic_modulus: f64,
    /// Shear modulus, Pa.
    pub shear_modulus: f64,
}

/// One calibration factor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Factor {
    /// Short symbol (the paper's A-H).
    pub symbol: String,
    /// Dotted path of the model parameter it sets.
    pub parameter: String,
    /// Low level (coded -1), in the parameter's SI unit.
    pub low: f64,
    /// High level (coded +1), in the parameter's SI unit.
    pub high: f64,
}

/// A measured response a calibration fits a surface to and targets.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum ResponseKind {
    /// The angle of repose of the lifting-cylinder test, degrees (target:
    /// `measured.repose_angle_deg`).
    ReposeAngle,
    /// The bulk density, kg/m^3 (target: `measured.bulk_density`): from the bulk-density
    /// test of `calibration.bulk_density_rig` when given, else the lifting cylinder's fill
    /// before the lift, by its height.
    BulkDensity,
}

impl ResponseKind {
    /// The config spelling.
    pub fn name(self) -> &'static str {
        match self {
            ResponseKind::ReposeAngle => "repose_angle",
            ResponseKind::BulkDensity => "bulk_density",
        }
    }

    /// Column name in the design tables and charts.
    pub fn column(self) -> &'static str {
        match self {
            ResponseKind::ReposeAngle => "angle",
            ResponseKind::BulkDensity => "bulk_density",
        }
    }

    /// Unit, as printed.
    pub fn unit(self) -> &'static str {
        match self {
            ResponseKind::ReposeAngle => "deg",
            ResponseKind::BulkDensity => "kg/m^3",
        }
    }

    /// The measured value the calibration targets.
    pub fn measured(self, m: &Measured) -> f64 {
        match self {
            ResponseKind::ReposeAngle => m.repose_angle_deg,
            ResponseKind::BulkDensity => m.bulk_density,
        }
    }

    /// The measured value's config key.
    pub fn measured_key(self) -> &'static str {
        match self {
            ResponseKind::ReposeAngle => "measured.repose_angle_deg",
            ResponseKind::BulkDensity => "measured.bulk_density",
        }
    }
}

fn default_responses() -> Vec<ResponseKind> {
    vec![ResponseKind::ReposeAngle]
}

fn is_default_responses(r: &[ResponseKind]) -> bool {
    r == [ResponseKind::ReposeAngle]
}

/// Calibration factors and ranges, and the responses calibrated against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Symbols of dummy (virtual) factors of the screening design.
    pub dummies: Vec<String>,
    /// The factors.
    pub factors: Vec<Factor>,
    /// The responses fitted and targeted (default: the repose angle alone). With more than
    /// one, each stage fits a surface to each and the optimum maximises the Derringer-Suich
    /// overall desirability (geometric mean of the responses' desirabilities).
    #[serde(
        default = "default_responses",
        skip_serializing_if = "is_default_responses"
    )]
    pub responses: Vec<ResponseKind>,
    /// The bulk-density test each design point also runs when `bulk_density` is a
    /// response (the same model, this rig; `test = "bulk_density"`). Absent: the bulk
    /// density of the lifting cylinder's fill is used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk_density_rig: Option<Rig>,
    /// Most replicates of the central composite design (each with new factory seeds): the
    /// chain adds one while a response's surface is not supported by its runs (model
    /// p >= 0.05 or predicted R^2 <= 0) and its pure-error standard error per design point
    /// is above the response's target (1 deg, 10 kg/m^3). 1: never replicate. Default 2.
    #[serde(
        default = "default_ccd_replicates",
        skip_serializing_if = "is_default_ccd_replicates"
    )]
    pub max_ccd_replicates: u32,
}

fn default_ccd_replicates() -> u32 {
    2
}

fn is_default_ccd_replicates(n: &u32) -> bool {
    *n == default_ccd_replicates()
}

/// Most CCD replicates a config may ask for (each is 17-23 more runs per response test).
pub const MAX_CCD_REPLICATES: u32 = 10;

/// How the repose angle is measured from the final pile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Measurement {
    /// Side views rendered, evenly spaced in azimuth over 180 deg.
    pub views: u32,
    /// Image resolution, pixels per mm.
    pub px_per_mm: f64,
    /// Lower end of the fitted height window, fraction of the pile height.
    pub window_low: f64,
    /// Upper end of the fitted height window, fraction of the pile height.
    pub window_high: f64,
    /// Write snapshots for ParaView every this many seconds of simulated time, s (0 =
    /// none): VTK XML `snapshot_MS.vtp` (spheres: radius, clump, velocity, spin, the
    /// clump's contact force and coordination), `mesh_NAME_MS.vtp` per mesh in its pose,
    /// and `snapshots.pvd`, the collection that plays them as an animation.
    pub vtk_interval: f64,
    /// Write the bed as LAMMPS/LIGGGHTS text dumps, `fill.dump` (the settled fill, before
    /// the lift) and `final.dump` (the settled pile; with `simulation.pile_hold_time`,
    /// also `rest.dump`, the pile as it came to rest before the hold), columns `id mol type x y z radius
    /// mass` in SI units: for `gpudem measure-pile`, for another code to start from, or
    /// for `rig.factory.packing` (default false; not serialised when false, so config
    /// hashes keep their values).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub dumps: bool,
}
