//! `gpudem diagnose` on data with a hidden effect, reduced for CI: the 30-seed rig of
//! tests/data/tiny_calibration.toml under the EPSD rolling law, four conditions, five
//! simulated replicates (30 seeds scatter too much for three: the hidden case read
//! "MISSED"), two candidates, truths "none" and "cohesion". The full blind suite is
//! `gpudem diagnose --selftest` (five conditions, five candidates, four truths).

use gpudem::calibrate::CalibrateOptions;
use gpudem::config::{Config, RollingModel};
use gpudem::diagnose::selftest::{self, SelftestPlan, Truth};
use gpudem::diagnose::{DiagnoseOptions, SceneProfile};
use std::path::Path;

fn options(dir: &Path) -> DiagnoseOptions<'static> {
    DiagnoseOptions {
        runner: CalibrateOptions {
            out: dir.to_path_buf(),
            threads: 2,
            gpu: None,
            executor: Default::default(),
        },
        report_dir: dir.to_path_buf(),
        profile: SceneProfile::AsWritten,
        replicates: 5,
        candidates: vec!["cohesion".into(), "wall_friction".into()],
        refit: vec![("interactions.seed_seed.rolling_friction".into(), 0.05)],
        seed_base: 0,
        engine: "cpu".into(),
        qualification: None,
    }
}

#[test]
fn diagnose_names_hidden_cohesion_names_nothing_in_the_null_case_and_resumes() {
    // The EPSD law: under the constant directional torque, cohesion at 2e5 J/m^3 blows
    // this rig's runs up (bodies at 80-190 m/s in 3 of 3 seed sets), so neither the truth
    // nor cohesion's second probe could be simulated.
    let model = Config::load(Path::new("tests/data/tiny_calibration.toml"))
        .expect("fixture")
        .modified(|s| {
            s.effects.rolling_friction.model = RollingModel::ElasticPlasticSpringDashpot;
        })
        .expect("EPSD model");
    let dir = std::env::temp_dir().join(format!("gpudem-diagnose-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let plan = SelftestPlan {
        conditions: vec![(200.0, 11.0), (100.0, 11.0), (200.0, 14.0), (100.0, 14.0)],
        measured_replicates: 3,
        angle_noise_deg: 0.75,
        density_noise_rel: 0.02,
        truths: vec![
            Truth::none(),
            Truth::hidden("cohesion", 2.0e5),
            // Truths that differ from the model in form too (issue 19), neither difference
            // a candidate: 3-sphere seeds (the model has 5), and the mass rule that gives
            // the measured seed mass (the model keeps the extents: 21 % lighter seeds).
            Truth {
                differs: vec![("shape".into(), 0.0)],
                ..Truth::hidden("cohesion", 2.0e5)
            },
            Truth {
                differs: vec![("particle_mass".into(), 0.0)],
                ..Truth::none()
            },
        ],
    };
    let opt = options(&dir);
    let res = selftest::run(&model, &plan, &opt).expect("selftest runs");
    for c in &res {
        eprintln!(
            "truth {:?}: named {:?}, ambiguous {:?}, chi2/dof {:?} -> {:?}: {}",
            c.truth.effect,
            c.named,
            c.ambiguous_with,
            c.chi2_per_dof_before,
            c.chi2_per_dof_after,
            c.outcome
        );
    }
    assert_eq!(res[0].named, None, "null case: {}", res[0].outcome);
    // The hidden case: cohesion named, alone, the gap shrunk and the augmented model
    // carrying it. Measured with this design over seed_base 0, 1e5, ..., 9e5: named in 9
    // of 10 seed sets (chi^2/dof 6.5-19.6 -> 0.71-3.7; the miss fitted cohesion at its
    // range's top, which the at-bound guard refuses), and the null case named nothing in
    // 9 of 10 (once wall_friction, as the one-probe surrogate did too). With one probe at
    // 1e5 (before cohesion had a ladder) it was named in 2 of 5; a truth between the rungs
    // (1.5e5) in 3 of 5 (see the closing note of issue 15).
    assert!(res[1].pass, "hidden cohesion: {}", res[1].outcome);
    assert_eq!(
        res[1].named.as_deref(),
        Some("cohesion"),
        "hidden cohesion not named: {}",
        res[1].outcome
    );
    assert!(
        res[1].ambiguous_with.is_empty(),
        "{:?}",
        res[1].ambiguous_with
    );
    let (b, a) = (
        res[1].chi2_per_dof_before.unwrap(),
        res[1].chi2_per_dof_after.unwrap(),
    );
    assert!(a < b, "the gap did not shrink: chi2/dof {b} -> {a}");
    let aug = dir.join("cohesion").join("model_augmented.toml");
    let cfg = Config::load(&aug).expect("the augmented model loads");
    assert!(cfg.scene().effects.cohesion.enabled);
    // The fitted strength near the truth: within 25 %. Over 8 of the named seed sets the
    // fit gave 1.63e5-2.01e5 J/m^3 (mean 1.79e5, sd 1.3e4; the refitted rolling friction
    // takes a share of the gap), so the band leaves about one sd below the lowest. A 40 %
    // band let an augmented model at 1.6 x the fitted value (2.7e5) pass.
    let k = cfg.scene().effects.cohesion.energy_density;
    assert!(
        (k - 2.0e5).abs() < 0.25 * 2.0e5,
        "fitted cohesion {k} J/m^3"
    );
    // The model-form cases: right, or the honest "a gap left unexplained" (the verdict then
    // says the missing physics is not among the candidates); never another name. Over 5
    // seed sets of each (this design, seed_base 0 to 4e5): cohesion + shape named
    // cohesion in 3 and left the gap honestly in 2; the heavier seeds left it honestly in
    // 5 of 5 (with particle_mass a candidate, it was named in 3 of 5).
    for c in &res[2..] {
        assert!(c.pass, "{}: {}", c.truth.label(), c.outcome);
        assert!(
            c.named.is_none() || c.named.as_deref() == Some("cohesion"),
            "{}: named {:?}",
            c.truth.label(),
            c.named
        );
    }
    // The JSON the checks read.
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("cohesion").join("diagnosis.json")).unwrap(),
    )
    .unwrap();
    for k in [
        "named_effect",
        "ambiguous_with",
        "gap_before",
        "gap_after",
        "candidates",
        "suggested_measurement",
    ] {
        assert!(j.get(k).is_some(), "diagnosis.json lacks {k}");
    }
    assert!(j["gap_before"]["rmse"].is_number() && j["gap_before"].get("chi2_per_dof").is_some());
    // The gap per response (issue 19): both responses, their chi^2 summing to the total.
    for g in ["gap_before", "gap_after"] {
        let by = j[g]["by_response"].as_object().expect("by_response");
        let sum: f64 = ["repose_angle_deg", "bulk_density_kg_m3"]
            .iter()
            .map(|r| by[*r]["chi2"].as_f64().expect("chi2 per response"))
            .sum();
        let total = j[g]["chi2"].as_f64().unwrap();
        assert!(
            (sum - total).abs() <= 1e-9 * total.max(1.0),
            "{g}: {sum} vs {total}"
        );
    }
    for c in j["candidates"].as_array().unwrap() {
        for k in [
            "effect",
            "parameters",
            "chi2_per_dof",
            "delta_ic",
            "p_value",
            "chi2_by_response",
            "worsens",
            "at_bound",
        ] {
            assert!(c.get(k).is_some(), "candidate lacks {k}");
        }
        // A significant candidate passed the naming guards.
        if c["significant"] == true {
            assert_eq!(c["at_bound"], false, "{c}");
            assert!(c["worsens"].as_array().unwrap().is_empty(), "{c}");
        }
    }
    // Resume: the same plan again runs nothing new and reaches the same verdicts.
    let lines = |p: &Path| std::fs::read_to_string(p).unwrap().lines().count();
    let before = lines(&dir.join("runs.jsonl"));
    let again = selftest::run(&model, &plan, &opt).expect("selftest reruns");
    assert_eq!(
        lines(&dir.join("runs.jsonl")),
        before,
        "a rerun simulated again"
    );
    for (a, b) in res.iter().zip(&again) {
        assert_eq!(a.named, b.named);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_paper_measurements_parse() {
    let m = gpudem::diagnose::measurements::Measurements::load(Path::new(
        "configs/measurements/ginseng_paper.csv",
    ))
    .expect("paper csv");
    assert_eq!(m.conditions.len(), 1);
    let c = &m.conditions[0];
    assert_eq!(c.condition.lift_speed_mm_s, Some(50.0));
    assert_eq!(c.condition.cylinder_diameter_mm, Some(33.0));
}

#[test]
fn a_calibration_json_model_applies_its_final_parameters_and_names_its_significant_factors() {
    let dir = std::env::temp_dir().join(format!("gpudem-diag-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("calibration.json");
    std::fs::write(
        &p,
        r#"{"final_parameters": {"interactions.seed_seed.rolling_friction": 0.5, "interactions.seed_seed.restitution": 0.2},
            "stages": [{"stage": "screening", "significant": ["G", "C"]}]}"#,
    )
    .unwrap();
    let (cfg, sig) = gpudem::commands::diagnose::load_model(Some(&p), None).expect("loads");
    assert_eq!(
        cfg.parameter("interactions.seed_seed.rolling_friction"),
        Some(0.5)
    );
    assert_eq!(
        cfg.parameter("interactions.seed_seed.restitution"),
        Some(0.2)
    );
    assert_eq!(
        sig,
        vec![
            "interactions.seed_seed.rolling_friction".to_string(),
            "interactions.seed_seed.restitution".to_string()
        ]
    );
    std::fs::write(
        &p,
        r#"{"final_parameters": {"interactions.seed_seed.restitution": 7.0}}"#,
    )
    .unwrap();
    let e = gpudem::commands::diagnose::load_model(Some(&p), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("interactions.seed_seed.restitution"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}
