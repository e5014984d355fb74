//! The rules a scene must satisfy. Each broken rule is reported with the field's dotted
//! path, the value found and the rule, e.g.
//! `interactions.seed_seed.restitution = 1.3: must be in (0, 1]`.

use super::{CALIBRATABLE_PARAMETERS, Material, PairCoefficients, SceneFile, SizeDistribution};
use std::fmt;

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

/// Every rule of the model itself (not the calibration factors' ranges).
///
/// Long by design (about 400 lines): a flat list of independent rules, each a few lines
/// that name the field, the value and the rule, in the order of the config's sections, so
/// that one place holds everything a scene must satisfy and a new field's rule goes next
/// to its neighbours. Nothing in it branches on another rule's outcome.
fn model_rules(s: &SceneFile) -> Vec<Violation> {
    let mut c = Checker { found: Vec::new() };

    if s.name.trim().is_empty() {
        c.fail("name", "\"\"", "must not be empty");
    }
    let sim = &s.simulation;
    for (i, g) in sim.gravity.iter().enumerate() {
        c.finite(&format!("simulation.gravity[{i}]"), *g);
    }
    let f = sim.time_step_rayleigh_fraction;
    if c.finite("simulation.time_step_rayleigh_fraction", f) && f <= 0.0 {
        c.fail(
            "simulation.time_step_rayleigh_fraction",
            f,
            "must be positive: it is the time step as a fraction of the Rayleigh time (EDEM advises 0.2-0.4)",
        );
    } else if f.is_finite() && f > 1.0 {
        // The Rayleigh time of the smallest sphere (radius = half the smallest thickness) is
        // the stability limit of the explicit integration.
        let m = &s.materials.seed;
        let r = s.particles.thickness.min / 2.0;
        let t_r = crate::physics::time_scales::rayleigh_time(
            r,
            m.density,
            m.shear_modulus,
            m.poisson_ratio,
        );
        c.fail(
            "simulation.time_step_rayleigh_fraction",
            f,
            &format!(
                "must be in (0, 1]: the time step {:.3e} s would exceed the stability limit, the Rayleigh time {t_r:.3e} s of the smallest sphere (EDEM advises 0.2-0.4)",
                f * t_r
            ),
        );
    }
    c.positive("simulation.max_time", sim.max_time);
    for (path, v) in [
        ("simulation.fill_settle_time", sim.fill_settle_time),
        ("simulation.lift_time", sim.lift_time),
        ("simulation.pile_settle_time", sim.pile_settle_time),
    ] {
        if let Some(v) = v {
            c.positive(path, v);
        }
    }
    c.positive(
        "simulation.rest_kinetic_energy_per_seed",
        sim.rest_kinetic_energy_per_seed,
    );

    c.material("materials.seed", &s.materials.seed);
    c.material("materials.aluminium", &s.materials.aluminium);
    c.pair("interactions.seed_seed", &s.interactions.seed_seed);
    c.pair(
        "interactions.seed_aluminium",
        &s.interactions.seed_aluminium,
    );

    c.size("particles.length", &s.particles.length);
    c.size("particles.width", &s.particles.width);
    c.size("particles.thickness", &s.particles.thickness);
    let (l, w) = (s.particles.length.mean, s.particles.width.mean);
    if l.is_finite() && w.is_finite() && w > l {
        c.fail(
            "particles.width.mean",
            w,
            &format!("must be <= particles.length.mean ({l}): width is the ellipse's minor axis"),
        );
    }

    if s.effects.shape.spheres_per_seed == 0 {
        c.fail(
            "effects.shape.spheres_per_seed",
            0,
            "must be >= 1 (1 = one volume-equivalent sphere)",
        );
    }
    if s.effects.shape.spheres_per_seed > 64 {
        c.fail(
            "effects.shape.spheres_per_seed",
            s.effects.shape.spheres_per_seed,
            "must be <= 64",
        );
    }
    c.non_negative(
        "effects.size_distribution.std_scale",
        s.effects.size_distribution.std_scale,
    );
    c.non_negative(
        "effects.cohesion.energy_density",
        s.effects.cohesion.energy_density,
    );
    if s.effects.cohesion.energy_density > 1.0e6 {
        c.fail(
            "effects.cohesion.energy_density",
            s.effects.cohesion.energy_density,
            "must be <= 1e6 J/m^3 (moist granular media: 1e2-1e5; more glues the seeds into one lump)",
        );
    }

    let rig = &s.rig;
    c.positive("rig.cylinder_inner_diameter", rig.cylinder_inner_diameter);
    c.positive("rig.cylinder_height", rig.cylinder_height);
    c.positive("rig.cylinder_wall_thickness", rig.cylinder_wall_thickness);
    c.positive("rig.lift_speed", rig.lift_speed);
    c.positive("rig.plate_size", rig.plate_size);
    for (path, v) in [
        ("rig.cylinder_inner_diameter", rig.cylinder_inner_diameter),
        ("rig.cylinder_height", rig.cylinder_height),
        ("rig.cylinder_wall_thickness", rig.cylinder_wall_thickness),
        ("rig.plate_size", rig.plate_size),
    ] {
        if v.is_finite() && v > MAX_RIG_LENGTH {
            c.fail(
                path,
                v,
                &format!("must be at most {MAX_RIG_LENGTH} m: positions are f32, whose resolution 10 m from the origin (1 um) is already a tenth of a typical seed overlap"),
            );
        }
    }
    if rig.lift_speed.is_finite() && rig.lift_speed > MAX_LIFT_SPEED {
        c.fail(
            "rig.lift_speed",
            rig.lift_speed,
            &format!("must be at most {MAX_LIFT_SPEED} m/s (the paper lifts at 0.05 m/s; faster is removing the cylinder, not lifting it)"),
        );
    }
    if rig.plate_size.is_finite()
        && rig.cylinder_inner_diameter.is_finite()
        && rig.plate_size <= rig.cylinder_inner_diameter + 2.0 * rig.cylinder_wall_thickness
    {
        c.fail(
            "rig.plate_size",
            rig.plate_size,
            "must exceed the cylinder's outer diameter",
        );
    }
    if rig.factory.count == 0 {
        c.fail("rig.factory.count", 0, "must be >= 1");
    }
    c.positive("rig.factory.rate", rig.factory.rate);
    if let Some(r) = rig.factory.region_radius {
        let half_len = s.particles.length.max / 2.0;
        if c.finite("rig.factory.region_radius", r)
            && !(r > half_len && r <= rig.cylinder_inner_diameter / 2.0)
        {
            c.fail(
                "rig.factory.region_radius",
                r,
                &format!(
                    "must be above half the largest seed length ({half_len} m: the region must hold a seed) and at most the cylinder's inner radius ({} m: seeds start over the bore)",
                    rig.cylinder_inner_diameter / 2.0
                ),
            );
        }
    }
    if let Some(d) = rig.factory.drop_height {
        if c.finite("rig.factory.drop_height", d) && !(0.0..=1.0).contains(&d) {
            c.fail(
                "rig.factory.drop_height",
                d,
                "must be in [0, 1] m above the rim",
            );
        }
    }
    let max_len = s.particles.length.max;
    if rig.cylinder_inner_diameter.is_finite()
        && max_len.is_finite()
        && rig.cylinder_inner_diameter <= max_len
    {
        c.fail(
            "rig.cylinder_inner_diameter",
            rig.cylinder_inner_diameter,
            &format!("must exceed the largest seed length ({max_len} m): the factory region cannot hold one seed"),
        );
    }
    // Narrower than two seeds lying side by side, the fill is a column of single seeds
    // and not a bed whose flanks make an angle.
    let two_widths = 2.0 * s.particles.width.mean;
    if rig.cylinder_inner_diameter.is_finite()
        && two_widths.is_finite()
        && rig.cylinder_inner_diameter > max_len
        && rig.cylinder_inner_diameter < two_widths
    {
        c.fail(
            "rig.cylinder_inner_diameter",
            rig.cylinder_inner_diameter,
            &format!("must be at least two mean seed widths (2 x particles.width.mean = {two_widths} m): narrower, the seeds stand in a single column, not a bed"),
        );
    }
    if rig.cylinder_height.is_finite() && max_len.is_finite() && rig.cylinder_height <= max_len {
        c.fail(
            "rig.cylinder_height",
            rig.cylinder_height,
            &format!(
                "must exceed the largest seed length ({max_len} m): a lower cylinder holds no bed"
            ),
        );
    }
    let spheres = u64::from(rig.factory.count) * u64::from(s.effects.shape.spheres_per_seed);
    if spheres > MAX_SPHERES {
        c.fail(
            "rig.factory.count",
            rig.factory.count,
            &format!("count x effects.shape.spheres_per_seed = {spheres} spheres; at most {MAX_SPHERES}: each sphere holds about 1 kB of state (neighbour list, two spring tables), so a larger scene needs more than 4 GB"),
        );
    }

    let m = &s.measured;
    c.in_open_closed("measured.repose_angle_deg", m.repose_angle_deg, 0.0, 90.0);
    c.positive("measured.bulk_density", m.bulk_density);
    c.positive("measured.particle_density", m.particle_density);
    c.positive("measured.thousand_seed_weight", m.thousand_seed_weight);
    // With a mass-matched template the measured seed mass is a model input: it must be
    // consistent with the seed's size and density (the seed fills part of its bounding
    // elliptical cylinder: the paper's 52.5 mg is 0.84 of 878 kg/m^3 x pi/4 L W T).
    if s.effects.shape.match_ != crate::config::ShapeMatch::Extents {
        let p = &s.particles;
        let shape = std::f64::consts::FRAC_PI_4 * p.length.mean * p.width.mean * p.thickness.mean;
        let fill = m.thousand_seed_weight / 1000.0 / (s.materials.seed.density * shape);
        // (Only when its inputs passed their own rules: one broken value, one message.)
        let inputs_ok =
            s.materials.seed.density > 0.0 && shape > 0.0 && m.thousand_seed_weight > 0.0;
        if inputs_ok && fill.is_finite() && !(0.25..=2.0).contains(&fill) {
            c.fail(
                "measured.thousand_seed_weight",
                m.thousand_seed_weight,
                &format!(
                    "with effects.shape.match = {:?} the mean seed must weigh 0.25-2 times materials.seed.density x pi/4 L W T of the mean sizes ({:.3e} kg); this is {fill:.3e} times",
                    s.effects.shape.match_.name(),
                    s.materials.seed.density * shape
                ),
            );
        }
    }
    c.non_negative(
        "measured.thousand_seed_weight_std",
        m.thousand_seed_weight_std,
    );
    if c.finite("measured.moisture_content", m.moisture_content)
        && !(0.0..1.0).contains(&m.moisture_content)
    {
        c.fail(
            "measured.moisture_content",
            m.moisture_content,
            "must be in [0, 1)",
        );
    }
    c.in_open("measured.poisson_ratio", m.poisson_ratio, -1.0, 0.5);
    c.positive("measured.elastic_modulus", m.elastic_modulus);
    c.positive("measured.shear_modulus", m.shear_modulus);
    if m.bulk_density.is_finite()
        && m.particle_density.is_finite()
        && m.bulk_density >= m.particle_density
    {
        c.fail(
            "measured.bulk_density",
            m.bulk_density,
            &format!(
                "must be below measured.particle_density ({})",
                m.particle_density
            ),
        );
    }

    let mut symbols: Vec<&str> = Vec::new();
    for (i, d) in s.calibration.dummies.iter().enumerate() {
        let path = format!("calibration.dummies[{i}]");
        if d.trim().is_empty() {
            c.fail(&path, "\"\"", "must not be empty");
        } else if symbols.contains(&d.as_str()) {
            c.fail(&path, format!("{d:?}"), "symbol used twice");
        }
        symbols.push(d);
    }
    for (i, f) in s.calibration.factors.iter().enumerate() {
        let path = format!("calibration.factors[{i}]");
        if f.symbol.trim().is_empty() {
            c.fail(&format!("{path}.symbol"), "\"\"", "must not be empty");
        } else if symbols.contains(&f.symbol.as_str()) {
            c.fail(
                &format!("{path}.symbol"),
                format!("{:?}", f.symbol),
                "symbol used twice",
            );
        }
        symbols.push(&f.symbol);
        if !CALIBRATABLE_PARAMETERS.contains(&f.parameter.as_str()) {
            c.fail(
                &format!("{path}.parameter"),
                format!("{:?}", f.parameter),
                &format!("must be one of {}", CALIBRATABLE_PARAMETERS.join(", ")),
            );
        }
        let ok_lo = c.finite(&format!("{path}.low"), f.low);
        let ok_hi = c.finite(&format!("{path}.high"), f.high);
        if ok_lo && ok_hi && f.low >= f.high {
            c.fail(
                &format!("{path}.high"),
                f.high,
                &format!("must be > low ({})", f.low),
            );
        }
    }

    let ms = &s.measurement;
    if ms.views == 0 || ms.views > 36 {
        c.fail("measurement.views", ms.views, "must be in 1..=36");
    }
    c.positive("measurement.px_per_mm", ms.px_per_mm);
    if ms.px_per_mm.is_finite() && ms.px_per_mm > 100.0 {
        c.fail(
            "measurement.px_per_mm",
            ms.px_per_mm,
            "must be <= 100 (images would exceed memory)",
        );
    }
    let (lo, hi) = (ms.window_low, ms.window_high);
    if c.finite("measurement.window_low", lo)
        && c.finite("measurement.window_high", hi)
        && !(0.0 <= lo && lo < hi && hi <= 1.0)
    {
        c.fail(
            "measurement.window_high",
            hi,
            &format!("need 0 <= window_low ({lo}) < window_high <= 1"),
        );
    }
    c.non_negative("measurement.vtk_interval", ms.vtk_interval);

    // A scene that cannot run as a repose test.
    let g = sim.gravity;
    if g.iter().all(|x| x.is_finite()) && !(g[2] < 0.0 && g[2].abs() >= g[0].hypot(g[1])) {
        c.fail(
            "simulation.gravity",
            format!("{g:?}"),
            "must point down (negative z, the larger component): a repose test piles seeds on the plate under gravity",
        );
    }
    let g_norm = g[0].hypot(g[1]).hypot(g[2]);
    if g_norm.is_finite() && g_norm > MAX_GRAVITY {
        c.fail(
            "simulation.gravity",
            format!("{g:?}"),
            &format!(
                "its magnitude {g_norm:.4e} m/s^2 must be at most {MAX_GRAVITY} m/s^2 (100 g)"
            ),
        );
    }
    let (count, rate) = (f64::from(rig.factory.count), rig.factory.rate);
    if rate.is_finite() && rate > 0.0 && sim.max_time.is_finite() && count / rate > sim.max_time {
        c.fail(
            "rig.factory.count",
            rig.factory.count,
            &format!(
                "the factory needs count / rate = {:.3e} s to insert them at {rate} seeds/s, more than simulation.max_time ({} s)",
                count / rate,
                sim.max_time
            ),
        );
    }
    let m = &s.materials.seed;
    let r = s.particles.thickness.min / 2.0;
    if [
        m.density,
        m.shear_modulus,
        m.poisson_ratio,
        r,
        f,
        sim.max_time,
    ]
    .iter()
    .all(|x| x.is_finite())
        && m.density > 0.0
        && m.shear_modulus > 0.0
        && r > 0.0
        && f > 0.0
        && f <= 1.0
        && sim.max_time > 0.0
    {
        let dt = f * crate::physics::time_scales::rayleigh_time(
            r,
            m.density,
            m.shear_modulus,
            m.poisson_ratio,
        );
        let steps = sim.max_time / dt;
        if dt.is_nan() || dt > MAX_TIME_STEP {
            c.fail(
                "simulation.time_step_rayleigh_fraction",
                f,
                &format!(
                    "gives a time step of {dt:.3e} s (from the seed's moduli and size), above {MAX_TIME_STEP:e} s: a seed falling at 1 m/s would move a quarter of its size per step; check materials.seed"
                ),
            );
        }
        // (NaN steps, from an overflowing time step, is refused too.)
        if steps.is_nan() || steps > MAX_STEPS {
            c.fail(
                "simulation.max_time",
                sim.max_time,
                &format!(
                    "the run could take {steps:.3e} steps of {dt:.3e} s (the time step the seed's moduli and size allow), more than {MAX_STEPS:e}: lower max_time or check materials.seed"
                ),
            );
        }
    }
    c.found
}
