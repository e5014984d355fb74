//! The rules of the model itself, one flat list (see [`model_rules`]).

use super::*;

/// Every rule of the model itself (not the calibration factors' ranges).
///
/// Long by design (about 400 lines): a flat list of independent rules, each a few lines
/// that name the field, the value and the rule, in the order of the config's sections, so
/// that one place holds everything a scene must satisfy and a new field's rule goes next
/// to its neighbours. Nothing in it branches on another rule's outcome.
pub(super) fn model_rules(s: &SceneFile) -> Vec<Violation> {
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
    if let Some(v) = sim.pile_hold_time {
        c.non_negative("simulation.pile_hold_time", v);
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
    // Other wall materials: each named by a mesh (a material no mesh uses is a typo or a
    // leftover), each pair `seed_NAME` for a material of the config.
    for (name, m) in &s.materials.walls {
        let path = format!("materials.{name}");
        c.material(&path, m);
        if !s.geometry.meshes.iter().any(|g| &g.material == name) {
            c.fail(
                &path,
                name,
                "is the material of no mesh (geometry.meshes[k].material): the rig's walls are aluminium",
            );
        }
    }
    for (key, p) in &s.interactions.walls {
        let path = format!("interactions.{key}");
        c.pair(&path, p);
        let known = key
            .strip_prefix("seed_")
            .is_some_and(|n| s.materials.walls.contains_key(n));
        if !known {
            c.fail(
                &path,
                key,
                "must be seed_NAME for a [materials.NAME] of the config (the seed against that wall material)",
            );
        }
    }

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
    let rf = &s.effects.rolling_friction;
    c.non_negative(
        "effects.rolling_friction.viscous_damping",
        rf.viscous_damping,
    );
    if rf.viscous_damping > 1.0 {
        c.fail(
            "effects.rolling_friction.viscous_damping",
            rf.viscous_damping,
            "must be <= 1 (a damping ratio: 1 is critical damping of the rolling spring)",
        );
    }
    if rf.viscous_damping > 0.0
        && rf.model != crate::config::RollingModel::ElasticPlasticSpringDashpot
    {
        c.fail(
            "effects.rolling_friction.viscous_damping",
            rf.viscous_damping,
            "is the rolling dashpot of the elastic_plastic_spring_dashpot law: set effects.rolling_friction.model = \"elastic_plastic_spring_dashpot\" (the constant directional torque has no rolling spring to damp) or leave it at 0",
        );
    }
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
    let mut names = std::collections::BTreeSet::new();
    for (k, m) in s.geometry.meshes.iter().enumerate() {
        let at = |f: &str| format!("geometry.meshes[{k}].{f}");
        if m.name.is_empty()
            || !m
                .name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
        {
            c.fail(
                &at("name"),
                format!("{:?}", m.name),
                "must be letters, digits, '_' or '-' (it names the mesh's output files)",
            );
        } else if !names.insert(m.name.as_str()) {
            c.fail(&at("name"), &m.name, "must be unique among geometry.meshes");
        }
        if m.file.trim().is_empty() {
            c.fail(&at("file"), "\"\"", "must name an STL file");
        }
        if m.material != "aluminium" && !s.materials.walls.contains_key(&m.material) {
            c.fail(
                &at("material"),
                &m.material,
                &format!(
                    "must be \"aluminium\" or a material of the config ([materials.{}] with its density, poisson_ratio and shear_modulus; materials now: {})",
                    m.material,
                    std::iter::once("aluminium")
                        .chain(s.materials.walls.keys().map(String::as_str))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            );
        } else if s.wall_material(&m.material).is_none() {
            c.fail(
                &at("material"),
                &m.material,
                &format!(
                    "needs the seed's coefficients against it: [interactions.seed_{}] with restitution, static_friction and rolling_friction",
                    m.material
                ),
            );
        }
        c.positive(&at("scale"), m.scale);
        if let Some(f) = m.yield_force {
            c.positive(&at("yield_force"), f);
        }
        for (f, v) in [("rotate_deg", m.rotate_deg), ("translate", m.translate)] {
            for (i, x) in v.iter().enumerate() {
                c.finite(&format!("{}[{i}]", at(f)), *x);
            }
            if f == "translate" && v.iter().any(|x| x.abs() > MAX_RIG_LENGTH) {
                c.fail(
                    &at(f),
                    format!("{v:?}"),
                    &format!("must lie within {MAX_RIG_LENGTH} m of the origin (f32 positions)"),
                );
            }
        }
        let (start, stop) = match &m.motion {
            None => continue,
            Some(crate::config::MotionSpec::Translate {
                velocity,
                start,
                stop,
            }) => {
                for (i, x) in velocity.iter().enumerate() {
                    c.finite(&format!("{}[{i}]", at("motion.velocity")), *x);
                }
                (*start, *stop)
            }
            Some(crate::config::MotionSpec::Rotate {
                axis,
                center,
                rpm,
                start,
                stop,
            }) => {
                if !(axis.iter().all(|x| x.is_finite()) && axis.iter().any(|x| *x != 0.0)) {
                    c.fail(
                        &at("motion.axis"),
                        format!("{axis:?}"),
                        "must be a finite direction, not zero",
                    );
                }
                for (i, x) in center.iter().enumerate() {
                    c.finite(&format!("{}[{i}]", at("motion.center")), *x);
                }
                c.finite(&at("motion.rpm"), *rpm);
                (*start, *stop)
            }
        };
        c.non_negative(&at("motion.start"), start);
        if let Some(stop) = stop
            && !(stop.is_finite() && stop > start)
        {
            c.fail(
                &at("motion.stop"),
                stop,
                "must be a time after motion.start",
            );
        }
    }
    if let Some(m) = &rig.cylinder_mesh {
        if m.file.trim().is_empty() {
            c.fail("rig.cylinder_mesh.file", "\"\"", "must name an STL file");
        }
        if rig.test != crate::config::RigTest::LiftingCylinder {
            c.fail(
                "rig.cylinder_mesh",
                &m.file,
                "applies to the lifting-cylinder test only",
            );
        }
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
    if let Some(f) = &rig.factory.packing {
        if f.trim().is_empty() {
            c.fail("rig.factory.packing", "\"\"", "must name a dump file");
        }
        if s.effects.shape.spheres_per_seed != 1 {
            c.fail(
                "effects.shape.spheres_per_seed",
                s.effects.shape.spheres_per_seed,
                "must be 1 with rig.factory.packing (a dump holds sphere centres, not clump orientations)",
            );
        }
        if s.effects.size_distribution.enabled {
            c.fail(
                "effects.size_distribution.enabled",
                true,
                "must be false with rig.factory.packing (the dump gives every seed's radius)",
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
