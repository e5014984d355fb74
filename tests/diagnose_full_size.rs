//! `gpudem diagnose` on measured data at full size (issue 19, part 1): the model's rig as
//! written, and the bulk density from the bulk-density test of
//! `calibration.bulk_density_rig` beside every lifting-cylinder run, as the measurement was
//! made (GB/T 3543: filled to overflowing, struck off, weighed), not from the lifting
//! cylinder's fill. On the 30-seed fixture with a 20 mm x 12 mm container of 60 seeds, to
//! stay cheap (about 10 s).

use gpudem::calibrate::CalibrateOptions;
use gpudem::config::{Config, ResponseKind, RigTest};
use gpudem::diagnose::measurements::Measurements;
use gpudem::diagnose::{DiagnoseOptions, SceneProfile};
use std::path::Path;

#[test]
fn full_size_diagnosis_takes_the_bulk_density_from_the_bulk_density_test() {
    let model = Config::load(Path::new("tests/data/tiny_calibration.toml"))
        .expect("fixture")
        .modified(|s| {
            let mut rig = s.rig.clone();
            rig.test = RigTest::BulkDensity;
            rig.cylinder_inner_diameter = 0.020;
            rig.cylinder_height = 0.012;
            rig.factory.count = 60;
            s.calibration.bulk_density_rig = Some(rig);
            s.calibration.responses = vec![ResponseKind::ReposeAngle, ResponseKind::BulkDensity];
        })
        .expect("model with a bulk-density rig");
    let meas = Measurements::parse(
        "test,lift_speed_mm_s,cylinder_diameter_mm,repose_angle_deg,bulk_density_kg_m3,replicate\n\
         repose_lift,,,30.0,400.0,1\n",
        "test",
    )
    .expect("measurements");
    let dir = std::env::temp_dir().join(format!("gpudem-diagnose-full-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opt = DiagnoseOptions {
        runner: CalibrateOptions {
            out: dir.clone(),
            threads: 2,
            gpu: None,
            executor: Default::default(),
        },
        report_dir: dir.clone(),
        profile: SceneProfile::AsWritten,
        replicates: 2,
        candidates: vec!["wall_friction".into()],
        refit: vec![("interactions.seed_seed.rolling_friction".into(), 0.05)],
        seed_base: 0,
        engine: "cpu".into(),
        qualification: Some("a test qualification".into()),
    };
    let d = gpudem::diagnose::diagnose(&model, &meas, &opt).expect("diagnosis");
    assert!(
        d.scene.contains("full size") && d.scene.contains("bulk-density test beside each run"),
        "{}",
        d.scene
    );
    // The qualification is in the JSON and at the top of the report.
    assert_eq!(d.qualification.as_deref(), Some("a test qualification"));
    let md = std::fs::read_to_string(dir.join("diagnosis.md")).expect("diagnosis.md");
    assert!(md.contains("**Warning:** a test qualification."), "{md}");
    // The store: the model's runs (seeds 1 and 2) are two lifting-cylinder runs (with an
    // angle) and two bulk-density tests (without).
    let text = std::fs::read_to_string(dir.join("runs.jsonl")).expect("runs.jsonl");
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("a record"))
        .collect();
    let model_runs = |with_angle: bool| -> Vec<f64> {
        recs.iter()
            .filter(|r| {
                r["seed"].as_u64().is_some_and(|s| s <= 2) && r["angle_deg"].is_null() != with_angle
            })
            .map(|r| r["bulk_density_kg_m3"].as_f64().expect("a bulk density"))
            .collect()
    };
    let (lifting, bulk_tests) = (model_runs(true), model_runs(false));
    // Every run of this diagnosis is in the fresh store, and the count says so.
    assert_eq!(d.simulations, recs.len(), "simulations against the store");
    assert_eq!((lifting.len(), bulk_tests.len()), (2, 2), "{text}");
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let simulated = d
        .residuals_before
        .iter()
        .find(|p| p.response.column() == "bulk_density_kg_m3")
        .expect("a bulk-density point")
        .simulated;
    assert!(
        (simulated - mean(&bulk_tests)).abs() < 1e-9 * simulated,
        "simulated {simulated} against the bulk tests' {bulk_tests:?} and the fills' {lifting:?}"
    );
    // The 11 mm lifting cylinder's fill and the 20 mm container read differently, so the
    // check above can tell the two sources apart.
    assert!(
        (mean(&lifting) - mean(&bulk_tests)).abs() > 1.0,
        "{lifting:?} {bulk_tests:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
