//! Config parsing and validation, and the CLI's behaviour on bad configs.

use gpudem::config::{Config, ConfigError, GINSENG_REPOSE_TOML};
use std::process::Command;

#[test]
fn embedded_config_is_valid_and_carries_the_papers_numbers() {
    let cfg = Config::embedded_default();
    let s = cfg.scene();
    assert_eq!(s.materials.seed.density, 878.0);
    assert_eq!(s.materials.aluminium.density, 2700.0);
    assert_eq!(s.particles.length.mean, 5.90e-3);
    assert_eq!(s.particles.width.std, 0.41e-3);
    assert_eq!(s.particles.thickness.max, 4.02e-3);
    assert_eq!(s.measured.bulk_density, 513.0);
    assert_eq!(s.measured.thousand_seed_weight, 0.0525);
    assert_eq!(s.measured.repose_angle_deg, 38.52);
    assert_eq!(s.interactions.seed_seed.restitution, 0.346);
    assert_eq!(s.interactions.seed_seed.static_friction, 0.769);
    assert_eq!(s.interactions.seed_seed.rolling_friction, 0.49);
    assert_eq!(s.rig.cylinder_inner_diameter, 0.033);
    assert_eq!(s.rig.cylinder_height, 0.098);
    assert_eq!(s.rig.lift_speed, 0.05);
    // The bore filled to its rim (the paper's EDEM model generated 1400, which overflow).
    assert_eq!(s.rig.factory.count, 822);
    assert_eq!(s.rig.factory.rate, 5000.0);
    assert_eq!(s.calibration.factors.len(), 8);
    // E = 2 G (1 + nu) = 2 * 1.66 MPa * 1.31 = 4.35 MPa, the paper's measured 4.36 MPa.
    assert!((s.materials.seed.young_modulus() - 4.3492e6).abs() < 1e2);
}

#[test]
fn file_on_disk_is_the_embedded_one() {
    let disk = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/ginseng_repose.toml"
    ))
    .unwrap();
    assert_eq!(disk, GINSENG_REPOSE_TOML);
}

fn with(replace: &str, by: &str) -> String {
    assert!(
        GINSENG_REPOSE_TOML.contains(replace),
        "{replace:?} not in the config"
    );
    GINSENG_REPOSE_TOML.replacen(replace, by, 1)
}

fn violations(text: &str) -> Vec<String> {
    match Config::from_toml_str(text, "test") {
        Err(ConfigError::Invalid(v)) => v.iter().map(|v| v.to_string()).collect(),
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn restitution_above_one_is_refused_with_path_value_and_rule() {
    let v = violations(&with("restitution = 0.346", "restitution = 1.3"));
    assert_eq!(
        v,
        vec!["interactions.seed_seed.restitution = 1.3: must be in (0, 1]"]
    );
}

#[test]
fn every_material_rule_is_enforced() {
    let cases = [
        (
            "shear_modulus = 1.66e6",
            "shear_modulus = -1.0",
            "materials.seed.shear_modulus = -1: must be at least 1e4 Pa: softer, a seed under its own weight alone overlaps by more than 2 % of its radius (Hertz) and a bed far more, beyond the small-overlap contact law",
        ),
        // Found by tests/fuzz.rs: accepted, then an infinite time step or a NaN wall.
        (
            "cylinder_wall_thickness = 0.002",
            "cylinder_wall_thickness = 1e300",
            "rig.cylinder_wall_thickness = 1e300: must be at most 10 m: positions are f32, whose resolution 10 m from the origin (1 um) is already a tenth of a typical seed overlap",
        ),
        (
            "lift_speed = 0.05",
            "lift_speed = 1e300",
            "rig.lift_speed = 1e300: must be at most 10 m/s (the paper lifts at 0.05 m/s; faster is removing the cylinder, not lifting it)",
        ),
        (
            "gravity = [0.0, 0.0, -9.81]",
            "gravity = [0.0, 0.0, -1e300]",
            "simulation.gravity = [0.0, 0.0, -1e300]: its magnitude 1.0000e300 m/s^2 must be at most 981 m/s^2 (100 g)",
        ),
        (
            "density = 878.0",
            "density = 1e300",
            "materials.seed.density = 1e300: must be at most 3e4 kg/m^3: denser than any solid (osmium: 22590 kg/m^3)",
        ),
        (
            "shear_modulus = 1.66e6",
            "shear_modulus = 1e-300",
            "materials.seed.shear_modulus = 1e-300: must be at least 1e4 Pa: softer, a seed under its own weight alone overlaps by more than 2 % of its radius (Hertz) and a bed far more, beyond the small-overlap contact law",
        ),
        (
            "poisson_ratio = 0.31 ",
            "poisson_ratio = 0.5 ",
            "materials.seed.poisson_ratio = 0.5: must be in (-1, 0.5)",
        ),
        (
            "static_friction = 0.55",
            "static_friction = -0.1",
            "interactions.seed_aluminium.static_friction = -0.1: must be >= 0",
        ),
        (
            "rolling_friction = 0.49",
            "rolling_friction = nan",
            "interactions.seed_seed.rolling_friction = NaN: must be a finite number",
        ),
        (
            "spheres_per_seed = 5",
            "spheres_per_seed = 0",
            "effects.shape.spheres_per_seed = 0: must be >= 1 (1 = one volume-equivalent sphere)",
        ),
        (
            "max_time = 8.0",
            "max_time = inf",
            "simulation.max_time = inf: must be a finite number",
        ),
        (
            "max_time = 8.0",
            "max_time = 8.0\nlift_time = 0.0",
            "simulation.lift_time = 0: must be > 0",
        ),
        (
            "max_time = 8.0",
            "max_time = 8.0\nfill_settle_time = -1.0",
            "simulation.fill_settle_time = -1: must be > 0",
        ),
        // Scenes that cannot exist as a repose test (issue 18): refused before any step.
        (
            "gravity = [0.0, 0.0, -9.81]",
            "gravity = [0.0, 0.0, 9.81]",
            "simulation.gravity = [0.0, 0.0, 9.81]: must point down (negative z, the larger component): a repose test piles seeds on the plate under gravity",
        ),
        (
            "gravity = [0.0, 0.0, -9.81]",
            "gravity = [0.0, 0.0, 0.0]",
            "simulation.gravity = [0.0, 0.0, 0.0]: must point down (negative z, the larger component): a repose test piles seeds on the plate under gravity",
        ),
        (
            "count = 822 ",
            "count = 1000000000 ",
            "rig.factory.count = 1000000000: the factory needs count / rate = 2.000e5 s to insert them at 5000 seeds/s, more than simulation.max_time (8 s)",
        ),
        (
            "shear_modulus = 1.66e6 ",
            "shear_modulus = 1e300 ",
            "simulation.max_time = 8: the run could take 3.213e152 steps of 2.490e-152 s (the time step the seed's moduli and size allow), more than 1e8: lower max_time or check materials.seed",
        ),
        (
            "high = 0.42",
            "high = 0.9",
            "calibration.factors[0].high = 0.9: outside what materials.seed.poisson_ratio allows (must be in (-1, 0.5)): every run of the calibration would be refused",
        ),
        (
            "cylinder_inner_diameter = 0.033",
            "cylinder_inner_diameter = 0.008",
            "rig.cylinder_inner_diameter = 0.008: must be at least two mean seed widths (2 x particles.width.mean = 0.00938 m): narrower, the seeds stand in a single column, not a bed",
        ),
        (
            "cylinder_height = 0.098",
            "cylinder_height = 0.005",
            "rig.cylinder_height = 0.005: must exceed the largest seed length (0.00688 m): a lower cylinder holds no bed",
        ),
        (
            "count = 822 ",
            "count = 900000 ",
            "rig.factory.count = 900000: count x effects.shape.spheres_per_seed = 4500000 spheres; at most 4000000: each sphere holds about 1 kB of state (neighbour list, two spring tables), so a larger scene needs more than 4 GB",
        ),
        (
            "time_step_rayleigh_fraction = 0.2",
            "time_step_rayleigh_fraction = 0.0",
            "simulation.time_step_rayleigh_fraction = 0: must be positive: it is the time step as a fraction of the Rayleigh time (EDEM advises 0.2-0.4)",
        ),
    ];
    for (from, to, expected) in cases {
        let v = violations(&with(from, to));
        assert!(v.iter().any(|x| x == expected), "{to}: got {v:?}");
    }
}

#[test]
fn several_problems_are_reported_together() {
    let text = with("restitution = 0.346", "restitution = 0.0").replacen(
        "density = 878.0",
        "density = -5.0",
        1,
    );
    assert_eq!(violations(&text).len(), 2);
}

/// The rolling law is a named option of the config: EPSD parses, changes the config's
/// hash (a run store must not mix the two laws), and an unknown law is refused with the
/// known ones named.
#[test]
fn the_rolling_law_is_a_named_option() {
    let cdt = Config::from_toml_str(GINSENG_REPOSE_TOML, "test").unwrap();
    let text = with(
        "model = \"constant_directional_torque\"",
        "model = \"elastic_plastic_spring_dashpot\"",
    );
    let epsd = Config::from_toml_str(&text, "test").unwrap();
    assert_eq!(
        epsd.scene().effects.rolling_friction.model,
        gpudem::config::RollingModel::ElasticPlasticSpringDashpot
    );
    assert_ne!(epsd.hash_hex(), cdt.hash_hex());
    let bad = with(
        "model = \"constant_directional_torque\"",
        "model = \"epsd\"",
    );
    match Config::from_toml_str(&bad, "test") {
        Err(ConfigError::Parse { message, .. }) => assert!(
            message.contains("elastic_plastic_spring_dashpot")
                && message.contains("constant_directional_torque"),
            "{message}"
        ),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

/// `effects.rolling_friction.viscous_damping` (the EPSD law's type-C rolling dashpot):
/// written as 0 it is the config without it (same hash); a ratio changes the model; it is
/// refused beside the constant directional torque (which has no spring to damp), below 0
/// and above 1 (critical damping), each with the field, the value and the rule.
#[test]
fn the_rolling_dashpot_is_an_epsd_option_with_its_rules() {
    let law = "model = \"constant_directional_torque\"";
    let line = "viscous_damping = 0.0";
    let epsd = |eta: &str| {
        with(law, "model = \"elastic_plastic_spring_dashpot\"").replacen(
            line,
            &format!("viscous_damping = {eta}"),
            1,
        )
    };
    let plain = Config::from_toml_str(
        &with(law, "model = \"elastic_plastic_spring_dashpot\"").replacen(line, "", 1),
        "test",
    )
    .unwrap();
    let zero = Config::from_toml_str(&epsd("0.0"), "test").unwrap();
    assert_eq!(zero.hash_hex(), plain.hash_hex());
    let damped = Config::from_toml_str(&epsd("0.3"), "test").unwrap();
    assert_eq!(damped.scene().effects.rolling_friction.viscous_damping, 0.3);
    assert_ne!(damped.hash_hex(), plain.hash_hex());
    let cdt = violations(&with(line, "viscous_damping = 0.3"));
    assert_eq!(cdt.len(), 1, "{cdt:?}");
    assert!(
        cdt[0].starts_with("effects.rolling_friction.viscous_damping = 0.3: is the rolling dashpot of the elastic_plastic_spring_dashpot law"),
        "{cdt:?}"
    );
    assert_eq!(
        violations(&epsd("1.5")),
        vec![
            "effects.rolling_friction.viscous_damping = 1.5: must be <= 1 (a damping ratio: 1 is critical damping of the rolling spring)"
        ]
    );
    assert_eq!(
        violations(&epsd("-0.1")),
        vec!["effects.rolling_friction.viscous_damping = -0.1: must be >= 0"]
    );
}

/// `contact.tangential_limit`: absent and written out as the default give the same model
/// and hash (that the default is not serialised at all, so that existing run stores
/// resume, is guarded by the pinned hash of `the_config_hash_is_canonical_versioned_and_pinned`);
/// LIGGGHTS's form is a different model; a misspelt form is refused with the names that exist.
#[test]
fn the_tangential_limit_is_a_named_option_whose_default_keeps_the_hash() {
    let base = Config::from_toml_str(GINSENG_REPOSE_TOML, "test").unwrap();
    let line = "clamp_attractive_normal_force = false";
    let spelled = |form: &str| with(line, &format!("{line}\ntangential_limit = \"{form}\""));
    let default = Config::from_toml_str(&spelled("spring_and_damping"), "test").unwrap();
    assert_eq!(default.hash_hex(), base.hash_hex());
    let spring = Config::from_toml_str(&spelled("spring"), "test").unwrap();
    assert_eq!(
        spring.scene().contact.tangential_limit,
        gpudem::config::TangentialLimit::Spring
    );
    assert_ne!(spring.hash_hex(), base.hash_hex());
    match Config::from_toml_str(&spelled("liggghts"), "test") {
        Err(ConfigError::Parse { message, .. }) => assert!(
            message.contains("spring_and_damping") && message.contains("`spring`"),
            "{message}"
        ),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn unknown_field_is_rejected() {
    let text = with("seed = 1\n", "seed = 1\nsede = 2\n");
    match Config::from_toml_str(&text, "test") {
        Err(ConfigError::Parse { message, .. }) => assert!(message.contains("sede"), "{message}"),
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn factory_region_too_narrow_for_one_seed_is_refused() {
    let v = violations(&with(
        "cylinder_inner_diameter = 0.033",
        "cylinder_inner_diameter = 0.005",
    ));
    assert!(
        v.iter().any(|x| x.starts_with(
            "rig.cylinder_inner_diameter = 0.005: must exceed the largest seed length"
        )),
        "{v:?}"
    );
}

#[test]
fn run_with_a_bad_value_prints_field_value_rule_and_exits_2() {
    let dir = std::env::temp_dir().join(format!("gpudem-badcfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(&path, with("restitution = 0.346", "restitution = 1.3")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(["run", path.to_str().unwrap(), "--backend", "cpu", "--out"])
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert!(
        stderr.contains("interactions.seed_seed.restitution = 1.3: must be in (0, 1]"),
        "{stderr}"
    );
    assert!(
        !dir.join("out").exists(),
        "nothing may be written for a refused config"
    );
}

#[test]
fn diagnose_refuses_bad_input_with_the_field_the_value_and_the_rule() {
    let dir = std::env::temp_dir().join(format!("gpudem-diag-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad_csv = dir.join("bad.csv");
    std::fs::write(
        &bad_csv,
        "test,lift_speed_mm_s,repose_angle_deg\nrepose_lift,50,38.5\nrepose_lift,fast,38.0\n",
    )
    .unwrap();
    let good_csv = dir.join("good.csv");
    std::fs::write(&good_csv, "test,repose_angle_deg\nrepose_lift,38.5\n").unwrap();
    let cases: [(Vec<&str>, &str); 6] = [
        (vec!["diagnose"], "--measured"),
        (
            vec![
                "diagnose",
                "--measured",
                good_csv.to_str().unwrap(),
                "--candidates",
                "cohesion,rolling_damping",
            ],
            "rolling_damping is the dashpot of the elastic_plastic_spring_dashpot rolling law, and the model's rolling friction is constant_directional_torque",
        ),
        (
            vec![
                "diagnose",
                "--model",
                "no_such_model.toml",
                "--measured",
                good_csv.to_str().unwrap(),
            ],
            "no_such_model.toml",
        ),
        (
            vec!["diagnose", "--measured", bad_csv.to_str().unwrap()],
            "line 3, column `lift_speed_mm_s` = \"fast\": not a number",
        ),
        (
            vec![
                "diagnose",
                "--measured",
                good_csv.to_str().unwrap(),
                "--candidates",
                "magic",
            ],
            "unknown effect `magic`",
        ),
        (
            vec![
                "diagnose",
                "--measured",
                good_csv.to_str().unwrap(),
                "--replicates",
                "1",
            ],
            "--replicates 1",
        ),
    ];
    for (args, want) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_gpudem"))
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains(want),
            "{args:?}: wanted {want:?} in {stderr}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `--threads 0` is refused before anything runs (it printed "~inf min" and ran).
#[test]
fn zero_threads_are_refused_with_exit_2() {
    let dir = std::env::temp_dir().join(format!("gpudem-threads0-{}", std::process::id()));
    for args in [
        vec!["calibrate", "--threads", "0", "--out"],
        vec!["diagnose", "--selftest", "--threads", "0", "--out"],
        vec![
            "bench",
            "--scene",
            "configs/ginseng_repose_quick.toml",
            "--threads",
            "0",
            "--backend",
            "cpu",
            "--out",
        ],
    ] {
        let mut a: Vec<&str> = args.clone();
        let out_dir = dir.join(args[0]);
        if a[0] == "bench" {
            a.pop(); // bench has no --out
        }
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_gpudem"));
        cmd.current_dir(env!("CARGO_MANIFEST_DIR")).args(&a);
        if args[0] != "bench" {
            cmd.arg(&out_dir);
        }
        let o = cmd.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.contains("--threads") && stderr.contains("at least 1"),
            "{args:?}: {stderr}"
        );
        assert!(!out_dir.exists(), "{args:?}: nothing may be written");
    }
}

/// Every config shipped in configs/ loads and validates (a rule added to the validator
/// must not refuse the scenes the README and the guide tell users to run).
#[test]
fn every_shipped_config_validates() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut n = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            Config::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            n += 1;
        }
    }
    assert!(n >= 4, "configs found: {n}");
    // The optimisation specs (configs/optimize/SCENE.toml, of configs/SCENE.toml) and the
    // seeds' measurements (configs/seeds/, `gpudem init`'s input) are read as their
    // commands read them.
    let mut specs = 0;
    for e in std::fs::read_dir(format!("{dir}/optimize")).unwrap() {
        let p = e.unwrap().path();
        let scene = Config::load(&std::path::Path::new(dir).join(p.file_name().unwrap())).unwrap();
        gpudem::optimize::spec::OptimizeSpec::load(&p, &scene)
            .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        specs += 1;
    }
    let mut seeds = 0;
    for e in std::fs::read_dir(format!("{dir}/seeds")).unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        let seed: gpudem::init::SeedFile =
            toml::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        gpudem::init::build(&seed).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        seeds += 1;
    }
    assert!(specs >= 1 && seeds >= 1, "{specs} specs, {seeds} seeds");
}

#[test]
fn calibration_responses_and_the_bulk_density_rig_are_checked() {
    let v = violations(&with(
        r#"responses = ["repose_angle", "bulk_density"]"#,
        "responses = []",
    ));
    assert!(
        v.iter()
            .any(|x| x.starts_with("calibration.responses = []: needs at least one response")),
        "{v:?}"
    );
    let v = violations(&with(
        r#"responses = ["repose_angle", "bulk_density"]"#,
        r#"responses = ["bulk_density", "bulk_density"]"#,
    ));
    assert!(
        v.iter()
            .any(|x| x.contains("calibration.responses") && x.contains("listed twice")),
        "{v:?}"
    );
    // The bulk-density rig is refused when nothing would run it...
    let v = violations(&with(
        r#"responses = ["repose_angle", "bulk_density"]"#,
        r#"responses = ["repose_angle"]"#,
    ));
    assert!(
        v.iter().any(|x| x.starts_with("calibration.bulk_density_rig = (given): is only run when calibration.responses contains \"bulk_density\"")),
        "{v:?}"
    );
    // ...when it is not a bulk-density test...
    let v = violations(&with(
        "[calibration.bulk_density_rig]\ntest = \"bulk_density\"",
        "[calibration.bulk_density_rig]\ntest = \"lifting_cylinder\"",
    ));
    assert!(
        v.iter().any(|x| x.starts_with(
            "calibration.bulk_density_rig.test = \"lifting_cylinder\": must be \"bulk_density\""
        )),
        "{v:?}"
    );
    // ...and when it breaks a rig rule, under its own path (the main rig is fine).
    let v = violations(&with("count = 360", "count = 0"));
    assert!(
        v.iter()
            .any(|x| x.starts_with("calibration.bulk_density_rig.factory.count = 0")),
        "{v:?}"
    );
    assert!(v.iter().all(|x| !x.starts_with("rig.")), "{v:?}");
    // An unknown response is a parse error naming it.
    let text = with(
        r#"responses = ["repose_angle", "bulk_density"]"#,
        r#"responses = ["porosity"]"#,
    );
    match Config::from_toml_str(&text, "test") {
        Err(ConfigError::Parse { message, .. }) => {
            assert!(message.contains("porosity"), "{message}")
        }
        other => panic!("expected a parse error, got {other:?}"),
    }
}

#[test]
fn the_quick_config_is_the_one_quick_rig_of_calibrate_and_diagnose() {
    // configs/ginseng_repose_quick.toml, calibrate's quick scene and diagnose's quick profile
    // at the model's own condition are one rig (src/scene/quick.rs).
    let quick = Config::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/ginseng_repose_quick.toml"
    )))
    .unwrap();
    let full = Config::embedded_default();
    let cal = gpudem::calibrate::quick_scene(&full).unwrap();
    assert_eq!(quick.scene().rig, cal.scene().rig);
    assert_eq!(quick.scene().simulation, cal.scene().simulation);
    let diag = gpudem::diagnose::condition_config(
        &full,
        gpudem::diagnose::SceneProfile::Quick,
        &gpudem::diagnose::measurements::Condition {
            lift_speed_mm_s: None,
            cylinder_diameter_mm: None,
            fill_count: None,
        },
    )
    .unwrap();
    assert_eq!(diag.scene().rig, cal.scene().rig);
    assert_eq!(diag.scene().simulation, cal.scene().simulation);
    // Everything but the rig (and the calibration's responses) is the full config's.
    assert_eq!(quick.scene().materials, full.scene().materials);
    assert_eq!(quick.scene().particles, full.scene().particles);
    assert_eq!(quick.scene().effects, full.scene().effects);
    assert_eq!(quick.scene().measured, full.scene().measured);
}

/// The config hash is taken over gpudem's own canonical form, not over a crate's
/// formatting: the same scene spelled differently (comments, blank lines, number
/// spelling, a table moved) hashes the same; any value change, or an option set away
/// from its default, changes it; and the form of a fixed file is pinned, so that a change
/// to the form (which re-identifies every stored run) cannot pass unnoticed.
#[test]
fn the_config_hash_is_canonical_versioned_and_pinned() {
    let text = std::fs::read_to_string("tests/data/tiny_calibration.toml").unwrap();
    let base = Config::from_toml_str(&text, "tiny").unwrap();
    // Another spelling of the same scene: comments and blank lines gone, 0.2 written as
    // 2e-1, the [simulation] table moved from the top to the end.
    let mut lines: Vec<String> = text
        .lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(|l| l.split(" #").next().unwrap().trim_end().to_string())
        .collect();
    let start = lines
        .iter()
        .position(|l| l == "[simulation]")
        .expect("a [simulation] table");
    let end = lines[start + 1..]
        .iter()
        .position(|l| l.starts_with('['))
        .map_or(lines.len(), |k| start + 1 + k);
    let table: Vec<String> = lines.drain(start..end).collect();
    let respelled: Vec<String> = lines
        .into_iter()
        .chain(table)
        .map(|l| l.replace("window_low = 0.2", "window_low = 2e-1"))
        .collect();
    assert!(respelled.iter().any(|l| l == "window_low = 2e-1"));
    let other = Config::from_toml_str(&respelled.join("\n"), "tiny respelled").unwrap();
    assert_eq!(other.scene(), base.scene());
    assert_eq!(other.hash_hex(), base.hash_hex());
    assert!(base.canonical_form().starts_with("gpudem-config-v1\n{"));
    let changed = base
        .modified(|s| s.interactions.seed_seed.restitution += 1e-6)
        .unwrap();
    assert_ne!(changed.hash_hex(), base.hash_hex());
    let torsion = base
        .modified(|s| s.effects.rolling_friction.torsion = false)
        .unwrap();
    assert_ne!(torsion.hash_hex(), base.hash_hex());
    // Pinned: the canonical form of tests/data/tiny_calibration.toml. A deliberate change
    // to the file or to the form updates this value (and bumps CONFIG_HASH_VERSION for
    // the form).
    assert_eq!(base.hash_hex(), "52dffc229e7dcc19");
}

#[test]
fn set_changes_any_field_by_its_path_and_refuses_what_does_not_fit() {
    let cfg = Config::embedded_default();
    let set = |a: &[&str]| cfg.with_settings(&a.iter().map(|s| s.to_string()).collect::<Vec<_>>());
    // Nothing set, or a field set to its own value: the same config, the same hash.
    assert_eq!(set(&[]).unwrap().hash_hex(), cfg.hash_hex());
    assert_eq!(
        set(&["rig.cylinder_height=0.098"]).unwrap().hash_hex(),
        cfg.hash_hex()
    );
    // A number, an integer, a field that was absent (an option), a boolean, a variant,
    // a list's element.
    let c = set(&[
        "rig.cylinder_height=0.18",
        "rig.factory.count=822",
        "simulation.pile_hold_time=1.5",
        "measurement.dumps=true",
        "effects.rolling_friction.model=elastic_plastic_spring_dashpot",
        "calibration.factors.6.high=0.6",
    ])
    .unwrap();
    let s = c.scene();
    assert_eq!(s.rig.cylinder_height, 0.18);
    assert_eq!(s.rig.factory.count, 822);
    assert_eq!(s.simulation.pile_hold_time, Some(1.5));
    assert!(s.measurement.dumps);
    assert_eq!(s.calibration.factors[6].high, 0.6);
    assert_ne!(c.hash_hex(), cfg.hash_hex());
    // An element of a list of numbers by its index.
    let g = set(&["simulation.gravity.2=-9.8", "simulation.gravity.0=0.1"]).unwrap();
    assert_eq!(g.scene().simulation.gravity, [0.1, 0.0, -9.8]);
    // Which paths name a number (`doe run` takes those as factors): one the scene holds,
    // an element of a list of numbers, an optional number left at its default.
    for (path, yes) in [
        ("rig.cylinder_height", true),
        ("rig.factory.count", true),
        ("simulation.gravity.2", true),
        ("simulation.pile_hold_time", true),
        ("simulation.gravity.3", false),
        ("rig.colour", false),
        ("effects.rolling_friction.model", false),
        ("rig.factory", false),
        ("rigs.count", false),
    ] {
        assert_eq!(cfg.has_numeric_field(path), yes, "{path}");
    }
    // Refusals name the path, the value and the rule.
    let cases = [
        (
            "rig.cylinder_hieght=0.18",
            "rig.cylinder_hieght = 0.18: does not fit the scene: unknown field `cylinder_hieght`",
        ),
        (
            "rigs.count=1",
            "rigs.count = 1: the scene has no section `rigs`",
        ),
        (
            "rig.cylinder_height=tall",
            "rig.cylinder_height = tall: the field holds 0.098: give a value of that type",
        ),
        (
            "rig.factory.count=822.5",
            "rig.factory.count = 822.5: does not fit the scene: invalid type: floating point `822.5`, expected u32",
        ),
        (
            "rig.cylinder_height=-1",
            "rig.cylinder_height = -1: must be > 0",
        ),
        (
            "calibration.factors.9.high=1",
            "calibration.factors.9.high = 1: `calibration.factors.9`: index 9 of a list of 8",
        ),
        (
            "rig.cylinder_height",
            "rig.cylinder_height = : --set takes PATH=VALUE (no `=`)",
        ),
        ("rig..x=1", "rig..x = 1: not a dotted field path"),
        (
            "simulation.gravity.3=1",
            "simulation.gravity.3 = 1: `simulation.gravity` is a list of 3: index it by 0-2",
        ),
        (
            "simulation.gravity.z=1",
            "simulation.gravity.z = 1: `simulation.gravity` is a list of 3: index it by 0-2",
        ),
        (
            "simulation.gravity.0=up",
            "simulation.gravity.0 = up: the element holds 0.0: give a number",
        ),
    ];
    for (a, expect) in cases {
        let e = set(&[a]).unwrap_err().to_string();
        assert!(e.contains(expect), "{a}: {e}");
    }
}
