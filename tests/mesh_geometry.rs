//! `[[geometry.meshes]]` (issue 16): extra mesh walls of a scene, read from STL files
//! relative to the config, placed by scale, rotation and translation, fixed or in
//! prescribed motion; refused field by field; a mesh no seed reaches leaves a run as it
//! was, bit for bit.

use gpudem::config::Config;
use std::path::{Path, PathBuf};

const TINY: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/tiny_calibration.toml"
);

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpudem-meshgeo-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The tiny fixture plus `extra` TOML (appended), written to `dir`/scene.toml and loaded.
fn scene(dir: &Path, extra: &str) -> Result<Config, String> {
    let text = std::fs::read_to_string(TINY).unwrap() + "\n" + extra;
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    Config::load(&path).map_err(|e| e.to_string())
}

/// A 40 mm square plate of two triangles in z = 0 (metres), as a binary STL.
fn square(dir: &Path, name: &str) {
    let tris = [
        [[-0.02, -0.02, 0.0], [0.02, -0.02, 0.0], [0.02, 0.02, 0.0]],
        [[-0.02, -0.02, 0.0], [0.02, 0.02, 0.0], [-0.02, 0.02, 0.0]],
    ];
    std::fs::write(dir.join(name), gpudem::scene::stl::write(&tris, true)).unwrap();
}

/// One aluminium mesh `a` on sq.stl (metres) with `extra` TOML lines in its table.
fn mesh(extra: &str) -> String {
    format!(
        "[[geometry.meshes]]\nname = \"a\"\nfile = \"sq.stl\"\nunits = \"m\"\nmaterial = \"aluminium\"\n{extra}\n"
    )
}

/// A wall material of its own, and the seed's coefficients against it.
const STEEL: &str =
    "[materials.steel]\ndensity = 7850.0\npoisson_ratio = 0.3\nshear_modulus = 7.9e10\n";
const SEED_STEEL: &str = "[interactions.seed_steel]\nrestitution = 0.4\nstatic_friction = 0.35\nrolling_friction = 0.2\n";

/// A mesh of another material than the rig's aluminium gets the seed's pair against
/// it (moduli from `[materials.NAME]`, coefficients from `[interactions.seed_NAME]`); an
/// aluminium mesh keeps the world's seed-wall pair.
#[test]
fn a_mesh_of_its_own_material_gets_the_seeds_pair_against_it() {
    let dir = tmp("material");
    square(&dir, "sq.stl");
    let mesh = |name: &str, material: &str| {
        format!(
            "[[geometry.meshes]]\nname = \"{name}\"\nfile = \"sq.stl\"\nunits = \"m\"\nmaterial = \"{material}\"\n"
        )
    };
    let cfg = scene(
        &dir,
        &(mesh("a", "aluminium") + &mesh("b", "steel") + STEEL + SEED_STEEL),
    )
    .unwrap();
    let s = cfg.scene();
    let (steel, c) = s.wall_material("steel").expect("steel");
    assert_eq!(steel.density, 7850.0);
    assert_eq!(c.static_friction, 0.35);
    let want = gpudem::physics::contact::PairParams::new(
        &s.materials.seed,
        steel,
        c,
        s.effects.rolling_friction.enabled,
    );
    let al = gpudem::scene::rig::mesh_wall(&cfg, 0, 0.01).unwrap();
    let st = gpudem::scene::rig::mesh_wall(&cfg, 1, 0.01).unwrap();
    assert_eq!(al.pair, None, "aluminium is the world's seed-wall pair");
    assert_eq!(st.pair, Some(want));
    // Steel is stiffer than aluminium (E 205 GPa against 67.5), the seed the softer side.
    let rig = gpudem::scene::rig::build(&cfg, 1).unwrap();
    assert!(want.e_star > rig.world.seed_wall.e_star);
    assert_eq!(want.mu_s, 0.35);
    // A changed pair is a changed scene: the config's identity covers it.
    let other = scene(
        &dir,
        &(mesh("a", "aluminium")
            + &mesh("b", "steel")
            + STEEL
            + &SEED_STEEL.replace("0.35", "0.36")),
    )
    .unwrap();
    assert_ne!(cfg.hash_hex(), other.hash_hex());
    // Its coefficients and moduli are model parameters for designs (`doe run` factors).
    assert_eq!(
        cfg.parameter("interactions.seed_steel.static_friction"),
        Some(0.35)
    );
    let rougher = cfg
        .with_model_parameter("interactions.seed_steel.static_friction", 0.5)
        .unwrap();
    let st = gpudem::scene::rig::mesh_wall(&rougher, 1, 0.01).unwrap();
    assert_eq!(st.pair.map(|p| p.mu_s), Some(0.5));
    let softer = cfg
        .with_model_parameter("materials.steel.shear_modulus", 1e9)
        .unwrap();
    assert_eq!(softer.scene().materials.walls["steel"].shear_modulus, 1e9);
    for path in [
        "interactions.seed_brass.static_friction",
        "materials.steel.density",
        "interactions.seed_steel.friction",
    ] {
        assert!(cfg.with_model_parameter(path, 0.5).is_err(), "{path}");
    }
    let e = cfg
        .with_model_parameter("interactions.seed_steel.static_friction", -0.5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("interactions.seed_steel.static_friction"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A compliant mesh's yield force reaches its wall (the contact law's cap: closed forms
/// in `gpudem validate`'s "mesh yielding" cases, on both engines); a rigid mesh has none;
/// the yield force is part of the scene's identity and a design factor.
#[test]
fn a_meshs_yield_force_reaches_its_wall_and_the_configs_identity() {
    let dir = tmp("yield");
    square(&dir, "sq.stl");
    let yield_of = |c: &Config| {
        gpudem::scene::rig::mesh_wall(c, 0, 0.01)
            .unwrap()
            .yield_force
    };
    let rigid = scene(&dir, &mesh("")).unwrap();
    let soft = scene(&dir, &mesh("yield_force = 0.25")).unwrap();
    assert_eq!(yield_of(&rigid), 0.0);
    assert_eq!(yield_of(&soft), 0.25);
    assert_ne!(rigid.hash_hex(), soft.hash_hex());
    // A design factor (`doe run`, `optimize`) where the file sets one; a rigid mesh has
    // none to vary, and a bad value is refused by the rule.
    let softer = soft
        .with_model_parameter("geometry.meshes.a.yield_force", 0.05)
        .unwrap();
    assert_eq!(yield_of(&softer), 0.05);
    assert!(
        rigid
            .with_model_parameter("geometry.meshes.a.yield_force", 0.05)
            .is_err()
    );
    let e = soft
        .with_model_parameter("geometry.meshes.a.yield_force", -1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("geometry.meshes[0].yield_force = -1"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mesh_specs_are_refused_with_their_field_value_and_rule() {
    let dir = tmp("refused");
    let cases = [
        (mesh("scale = 0.0"), "geometry.meshes[0].scale = 0"),
        (
            mesh("yield_force = 0.0"),
            "geometry.meshes[0].yield_force = 0: must be > 0",
        ),
        (
            mesh("yield_force = -0.5"),
            "geometry.meshes[0].yield_force = -0.5: must be > 0",
        ),
        (
            mesh("").replace("\"aluminium\"", "\"steel\""),
            "geometry.meshes[0].material = steel: must be \"aluminium\" or a material of the config ([materials.steel]",
        ),
        (
            mesh("").replace("\"aluminium\"", "\"steel\"") + STEEL,
            "geometry.meshes[0].material = steel: needs the seed's coefficients against it: [interactions.seed_steel]",
        ),
        (
            mesh("") + STEEL,
            "materials.steel = steel: is the material of no mesh",
        ),
        (
            mesh("") + SEED_STEEL,
            "interactions.seed_steel = seed_steel: must be seed_NAME for a [materials.NAME]",
        ),
        (
            mesh("").replace("\"aluminium\"", "\"steel\"")
                + &STEEL.replace("0.3", "0.7")
                + SEED_STEEL,
            "materials.steel.poisson_ratio = 0.7",
        ),
        (
            mesh("").replace("\"aluminium\"", "\"steel\"")
                + STEEL
                + &SEED_STEEL.replace("0.35", "-0.35"),
            "interactions.seed_steel.static_friction = -0.35",
        ),
        (
            mesh("") + &mesh(""),
            "geometry.meshes[1].name = a: must be unique",
        ),
        (
            mesh("motion = { kind = \"rotate\", axis = [0, 0, 0], center = [0, 0, 0], rpm = 30 }"),
            "geometry.meshes[0].motion.axis",
        ),
        (
            mesh(
                "motion = { kind = \"translate\", velocity = [0, 0, 1], start = 1.0, stop = 0.5 }",
            ),
            "geometry.meshes[0].motion.stop = 0.5: must be a time after motion.start",
        ),
        (mesh("motion = { kind = \"spin\", rpm = 3 }"), "spin"),
        (
            mesh("translate = [0, 0, 1e9]"),
            "geometry.meshes[0].translate",
        ),
        (
            mesh("").replace("name = \"a\"", "name = \"../a\""),
            "geometry.meshes[0].name = \"../a\": must be letters, digits",
        ),
    ];
    for (extra, want) in cases {
        let e = scene(&dir, &extra).expect_err(want);
        assert!(e.contains(want), "want {want:?}: {e}");
    }
    // A valid spec whose file is missing fails at the rig, naming the mesh.
    let cfg = scene(&dir, &mesh("")).unwrap();
    let e = gpudem::scene::rig::build(&cfg, 1).err().expect("no file");
    assert!(
        e.starts_with("geometry.meshes[0] (a): ") && e.contains("sq.stl"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mesh_is_placed_and_moved_as_its_spec_says() {
    let dir = tmp("placed");
    square(&dir, "sq.stl");
    // In mm, scaled 0.5, turned 90 deg about x (so it stands in the plane y = 0), moved
    // 0.3 m up, turning at 30 rpm about the z axis from t = 0.1 s.
    let cfg = scene(
        &dir,
        "[[geometry.meshes]]\nname = \"flap\"\nfile = \"sq.stl\"\nunits = \"mm\"\nmaterial = \"aluminium\"\nscale = 500.0\nrotate_deg = [90, 0, 0]\ntranslate = [0, 0, 0.3]\nmotion = { kind = \"rotate\", axis = [0, 0, 2], center = [0, 0, 0], rpm = 30, start = 0.1 }\n",
    )
    .unwrap();
    let w = gpudem::scene::rig::mesh_wall(&cfg, 0, 0.01).unwrap();
    // 0.04 file units x 1e-3 m/mm x 500 = 0.02 m wide, 0.02 m tall once turned.
    let (lo, hi) = w.mesh.bounds();
    assert!(
        (hi.x - lo.x - 0.02).abs() < 1e-6 && (hi.y - lo.y).abs() < 1e-7,
        "{lo} {hi}"
    );
    assert!(
        (lo.z - 0.29).abs() < 1e-6 && (hi.z - 0.31).abs() < 1e-6,
        "{lo} {hi}"
    );
    match w.motion {
        gpudem::state::MeshMotion::Rotate {
            axis,
            omega,
            start,
            stop,
            ..
        } => {
            assert_eq!(axis, glam::Vec3::Z);
            assert!((omega - std::f32::consts::PI).abs() < 1e-6, "{omega}");
            assert_eq!((start, stop), (0.1, f64::INFINITY));
        }
        m => panic!("{m:?}"),
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mesh_no_seed_reaches_leaves_the_run_bit_for_bit() {
    // Far from the rig (0.5 m below the plate), the mesh is tested every step and never
    // touched: angle, bulk density and fill height must be the same bits as without it.
    let dir = tmp("far");
    square(&dir, "sq.stl");
    let plain = Config::load(Path::new(TINY)).unwrap();
    let with = scene(
        &dir,
        "[[geometry.meshes]]\nname = \"far\"\nfile = \"sq.stl\"\nunits = \"m\"\nmaterial = \"aluminium\"\ntranslate = [0, 0, -0.5]\n",
    )
    .unwrap();
    assert_ne!(
        plain.hash_hex(),
        with.hash_hex(),
        "the mesh is part of the identity"
    );
    for seed in 1..=3 {
        let a = gpudem::run::run_repose(&plain, seed, &dir.join("a"), "cpu-reference").unwrap();
        let b = gpudem::run::run_repose(&with, seed, &dir.join("b"), "cpu-reference").unwrap();
        assert_eq!(a.repose_angle_deg, b.repose_angle_deg, "seed {seed}");
        assert_eq!(a.bulk_density_kg_m3, b.bulk_density_kg_m3, "seed {seed}");
        assert_eq!(a.fill_height_m, b.fill_height_m, "seed {seed}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_mesh_changed_in_place_changes_the_configs_identity() {
    // The run store answers a run by its config's hash: a mesh edited under the same
    // file name must not be answered from the old mesh's records.
    let dir = tmp("identity");
    square(&dir, "sq.stl");
    let spec = "[[geometry.meshes]]\nname = \"m\"\nfile = \"sq.stl\"\nunits = \"m\"\nmaterial = \"aluminium\"\ntranslate = [0, 0, -0.5]\n";
    let a = scene(&dir, spec).unwrap();
    let again = scene(&dir, spec).unwrap();
    assert_eq!(a.hash_hex(), again.hash_hex(), "same file, same identity");
    let tris = [[
        [-0.03f32, -0.02, 0.0],
        [0.02, -0.02, 0.0],
        [0.02, 0.02, 0.0],
    ]];
    std::fs::write(dir.join("sq.stl"), gpudem::scene::stl::write(&tris, true)).unwrap();
    let b = scene(&dir, spec).unwrap();
    assert_ne!(a.hash_hex(), b.hash_hex(), "edited mesh, new identity");
    // A parameter change keeps the digest (the file is not read again) and still moves
    // the hash by the parameter alone.
    let c = b
        .with_parameter("interactions.seed_seed.static_friction", 0.5)
        .unwrap();
    assert!(c.canonical_form().contains("asset \"sq.stl\""));
    assert_ne!(c.hash_hex(), b.hash_hex());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_meshs_scale_and_motion_are_model_parameters_for_designs() {
    let dir = tmp("params");
    square(&dir, "sq.stl");
    let cfg = scene(
        &dir,
        "[[geometry.meshes]]\nname = \"wheel\"\nfile = \"sq.stl\"\nunits = \"m\"\nmaterial = \"aluminium\"\nmotion = { kind = \"rotate\", axis = [1, 0, 0], center = [0, 0, 0], rpm = 30 }\n",
    )
    .unwrap();
    assert_eq!(
        cfg.parameter("geometry.meshes.wheel.motion.rpm"),
        Some(30.0)
    );
    let faster = cfg
        .with_model_parameter("geometry.meshes.wheel.motion.rpm", 45.0)
        .unwrap();
    match &faster.scene().geometry.meshes[0].motion {
        Some(gpudem::config::MotionSpec::Rotate { rpm, .. }) => assert_eq!(*rpm, 45.0),
        m => panic!("{m:?}"),
    }
    assert_ne!(faster.hash_hex(), cfg.hash_hex());
    let scaled = cfg
        .with_model_parameter("geometry.meshes.wheel.scale", 2.0)
        .unwrap();
    assert_eq!(scaled.scene().geometry.meshes[0].scale, 2.0);
    // Not parameters: another mesh's, a stop the file does not set, a bad value.
    for (path, v) in [
        ("geometry.meshes.hopper.motion.rpm", 1.0),
        ("geometry.meshes.wheel.motion.stop", 1.0),
        ("geometry.meshes.wheelx.scale", 1.0),
    ] {
        assert!(cfg.with_model_parameter(path, v).is_err(), "{path}");
    }
    let e = cfg
        .with_model_parameter("geometry.meshes.wheel.scale", -1.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("geometry.meshes[0].scale"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
