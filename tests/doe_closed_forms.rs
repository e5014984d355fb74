//! The DOE module against closed forms and its refusal of bad input.

use gpudem::doe::DoeError;
use gpudem::doe::analysis::{AnalysisRequest, Table, Units, analyze};
use gpudem::doe::design::{self, Alpha};
use gpudem::doe::model::ModelSpec;
use std::collections::BTreeMap;

fn req(model: &str) -> AnalysisRequest {
    AnalysisRequest {
        model: ModelSpec::parse(model),
        response: Some("y".into()),
        factors: None,
        dummies: vec![],
        units: Units::Coded,
        ranges: BTreeMap::new(),
        stepwise_alpha: None,
    }
}

fn table(csv: &str) -> Table {
    Table::parse_csv(csv, "test.csv").unwrap()
}

#[test]
fn saturated_design_fits_exactly_and_reports_undefined_tests() {
    // 2^2 with the interaction model: 4 runs, 4 terms; b = (X'X)^-1 X'y with X'X = 4 I.
    let t = table("A,B,y\n-1,-1,1\n1,-1,5\n-1,1,2\n1,1,10\n");
    let a = analyze(&t, &req("2fi")).unwrap();
    let b: Vec<f64> = a.coefficients.iter().map(|c| c.estimate).collect();
    let expected = [
        (1.0 + 5.0 + 2.0 + 10.0) / 4.0,
        (-1.0 + 5.0 - 2.0 + 10.0) / 4.0,
        (-1.0 - 5.0 + 2.0 + 10.0) / 4.0,
        (1.0 - 5.0 - 2.0 + 10.0) / 4.0,
    ];
    for (x, y) in b.iter().zip(expected) {
        assert!((x - y).abs() < 1e-12, "{b:?}");
    }
    assert_eq!(a.fit.df_residual, 0);
    let model = a.anova.iter().find(|r| r.source == "Model").unwrap();
    assert!(model.f.is_none() && model.p.is_none());
    assert!(model.note.as_deref().unwrap().contains("saturated"));
    assert!(a.coefficients.iter().all(|c| c.std_error.is_none()));
}

#[test]
fn exact_linear_response_gives_r2_one_and_no_residual() {
    let d = design::full_factorial(3, 3).unwrap();
    let mut csv = String::from("A,B,C,y\n");
    for r in &d.runs {
        csv.push_str(&format!(
            "{},{},{},{}\n",
            r[0],
            r[1],
            r[2],
            2.0 + 0.5 * r[0] - 1.5 * r[1] + 0.25 * r[2]
        ));
    }
    let a = analyze(&table(&csv), &req("linear")).unwrap();
    for (c, e) in a.coefficients.iter().zip([2.0, 0.5, -1.5, 0.25]) {
        assert!((c.estimate - e).abs() < 1e-12, "{}: {}", c.term, c.estimate);
    }
    assert!((a.r2 - 1.0).abs() < 1e-12);
    let res = a.anova.iter().find(|r| r.source == "Residual").unwrap();
    assert!(res.ss < 1e-20);
}

#[test]
fn lack_of_fit_is_undefined_without_replicates() {
    let t = table("A,B,y\n-1,-1,1\n1,-1,5\n-1,1,2\n1,1,9\n0,0,4.5\n");
    let a = analyze(&t, &req("linear")).unwrap();
    let lof = a.anova.iter().find(|r| r.source == "Lack of Fit").unwrap();
    assert!(lof.f.is_none() && lof.p.is_none());
    assert!(lof.note.as_deref().unwrap().contains("no replicated runs"));
    assert!(a.anova.iter().all(|r| r.source != "Pure Error"));
}

#[test]
fn pure_error_comes_from_replicated_points() {
    // Centre replicated 3 times: pure error = sum of squares about their mean, 2 df.
    let t = table("A,y\n-1,1\n1,3\n0,1.5\n0,2.5\n0,2.0\n");
    let a = analyze(&t, &req("linear")).unwrap();
    let pe = a.anova.iter().find(|r| r.source == "Pure Error").unwrap();
    assert_eq!(pe.df, 2);
    assert!((pe.ss - 0.5).abs() < 1e-12);
    let lof = a.anova.iter().find(|r| r.source == "Lack of Fit").unwrap();
    assert_eq!(lof.df, 1);
}

#[test]
fn plackett_burman_columns_are_balanced_and_orthogonal_for_every_size() {
    for n in [8, 12, 16, 20, 24] {
        let d = design::plackett_burman(n, n - 1, false, 0).unwrap();
        assert_eq!(d.runs.len(), n);
        for i in 0..n - 1 {
            assert_eq!(
                d.runs.iter().map(|r| r[i]).sum::<f64>(),
                0.0,
                "N={n}: column {i} unbalanced"
            );
            for j in i + 1..n - 1 {
                let dot: f64 = d.runs.iter().map(|r| r[i] * r[j]).sum();
                assert_eq!(dot, 0.0, "N={n}: columns {i},{j} not orthogonal");
            }
        }
    }
}

#[test]
fn fractional_factorial_follows_its_generator_and_is_refused_when_malformed() {
    let d = design::fractional_factorial(4, "D=ABC", 0).unwrap();
    assert_eq!(d.runs.len(), 8);
    for r in &d.runs {
        assert_eq!(r[3], r[0] * r[1] * r[2]);
    }
    assert!(design::fractional_factorial(4, "E=ABC", 0).is_err());
    assert!(design::fractional_factorial(4, "D=AXC", 0).is_err());
}

#[test]
fn ccd_and_box_behnken_have_the_textbook_shape() {
    let d = design::central_composite(3, Alpha::Rotatable, 9).unwrap();
    assert_eq!(d.runs.len(), 8 + 6 + 9);
    assert!((d.alpha.unwrap() - 1.681_792_830_507_429).abs() < 1e-12);
    let f = design::central_composite(3, Alpha::FaceCentred, 1).unwrap();
    assert_eq!(f.alpha, Some(1.0));
    let ins = design::central_composite(2, Alpha::Inscribed, 0).unwrap();
    assert!((ins.runs[0][0].abs() - 1.0 / 2f64.sqrt()).abs() < 1e-12);
    let b = design::box_behnken(3, 3).unwrap();
    assert_eq!(b.runs.len(), 12 + 3);
    assert!(
        b.runs
            .iter()
            .all(|r| r.iter().filter(|v| **v == 0.0).count() >= 1)
    );
}

#[test]
fn steepest_ascent_from_the_papers_steps_gives_table_10() {
    let p = design::steepest_path_from_steps(&[0.1, 0.7, 0.46], &[0.125, 0.025, 0.025], 5).unwrap();
    let table10 = [
        [0.100, 0.700, 0.460],
        [0.225, 0.725, 0.485],
        [0.350, 0.750, 0.510],
        [0.475, 0.775, 0.535],
        [0.600, 0.800, 0.560],
    ];
    for (a, b) in p.iter().zip(table10) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-12);
        }
    }
    // From a model: the largest coefficient moves one coded unit per step, others in proportion.
    let m = design::steepest_path_from_model(&[2.0, -1.0], 1.0, 2, true).unwrap();
    assert_eq!(m[2], vec![2.0, -1.0]);
    let d = design::steepest_path_from_model(&[2.0, -1.0], 1.0, 1, false).unwrap();
    assert_eq!(d[1], vec![-1.0, 0.5]);
}

#[test]
fn randomised_order_is_a_reproducible_permutation() {
    let mut a = design::central_composite(3, Alpha::Rotatable, 9).unwrap();
    let mut b = a.clone();
    a.randomize(42);
    b.randomize(42);
    assert_eq!(a.run_order, b.run_order);
    let mut sorted = a.run_order.clone();
    sorted.sort();
    assert_eq!(sorted, (1..=23).collect::<Vec<_>>());
    assert_ne!(a.run_order, (1..=23).collect::<Vec<_>>());
}

fn err(csv: &str, model: &str) -> String {
    match Table::parse_csv(csv, "bad.csv") {
        Err(e) => e.to_string(),
        Ok(t) => analyze(&t, &req(model))
            .map(|_| ())
            .unwrap_err()
            .to_string(),
    }
}

#[test]
fn bad_input_is_refused_with_row_column_and_reason() {
    let e = err("A,B,y\n-1,-1,1\n1,,5\n", "linear");
    assert!(
        e.contains("row 3") && e.contains("\"B\"") && e.contains("missing value"),
        "{e}"
    );
    let e = err("A,B,y\n-1,-1,1\n1,x,5\n", "linear");
    assert!(
        e.contains("row 3") && e.contains("\"B\"") && e.contains("not a finite number"),
        "{e}"
    );
    let e = err("A,a,y\n1,1,1\n", "linear");
    assert!(e.contains("used twice"), "{e}");
    let e = err("A,B,y\n-1,-1,1\n1,1,2\n", "linear");
    assert!(e.contains("2 runs but the model has 3 terms"), "{e}");
    let e = err("A,B,y\n-1,-1,3\n1,-1,3\n-1,1,3\n1,1,3\n", "linear");
    assert!(e.contains("constant"), "{e}");
}

#[test]
fn aliased_terms_are_named() {
    // B = A in every run: B is aliased with A.
    let t = table("A,B,y\n-1,-1,1\n1,1,3\n0,0,2.2\n1,1,3.1\n");
    match analyze(&t, &req("linear")) {
        Err(DoeError::Singular(m)) => {
            assert!(m.contains("term B is aliased") && m.contains("A"), "{m}")
        }
        other => panic!("expected Singular, got {other:?}"),
    }
}

#[test]
fn stepwise_keeps_hierarchy() {
    // y depends on A, B and A*B only; C and C^2 are noise-free zero. With hierarchy, A
    // stays while A*B stays even if A alone were insignificant.
    let d = design::central_composite(3, Alpha::Rotatable, 4).unwrap();
    let mut csv = String::from("A,B,C,y\n");
    for (i, r) in d.runs.iter().enumerate() {
        let noise = [0.01, -0.02, 0.015, -0.005, 0.0, 0.02, -0.01, 0.005][i % 8];
        csv.push_str(&format!(
            "{},{},{},{}\n",
            r[0],
            r[1],
            r[2],
            5.0 + 0.001 * r[0] + 2.0 * r[1] + 1.5 * r[0] * r[1] + noise
        ));
    }
    let mut rq = req("quadratic");
    rq.stepwise_alpha = Some(0.1);
    let a = analyze(&table(&csv), &rq).unwrap();
    let terms: Vec<&str> = a.coefficients.iter().map(|c| c.term.as_str()).collect();
    assert!(
        terms.contains(&"A*B") && terms.contains(&"A") && terms.contains(&"B"),
        "{terms:?}"
    );
    assert!(!terms.contains(&"C^2"), "{terms:?}");
    assert!(!a.removed_terms.is_empty());
}

#[test]
fn prediction_interval_of_a_straight_line_is_the_textbook_one() {
    // y = b0 + b1 A on A = -1, -1, 1, 1 with y = 1, 3, 5, 9: b0 = 4.5, b1 = 2.5, residuals
    // -1, 1, -2, 2, SSE = 10 on 2 df, MSE = 5; X'X = 4 I, so at A = 0.5 the leverage is
    // 1/4 + 0.25/4 = 0.3125 and the 95 % interval of m new runs' mean is
    // yhat +- t(0.975, 2) sqrt(5 (1/m + 0.3125)), t(0.975, 2) = 4.302653 (tables).
    let t = table("A,y\n-1,1\n-1,3\n1,5\n1,9\n");
    let a = analyze(&t, &req("linear")).unwrap();
    for m in [1usize, 4] {
        let (lo, hi) = a.prediction_interval(&[0.5], m).unwrap();
        let yhat = 4.5 + 2.5 * 0.5;
        let half = 4.302653 * (5.0 * (1.0 / m as f64 + 0.3125)).sqrt();
        // 1e-5: the table's t is given to 7 digits.
        assert!(
            (lo - (yhat - half)).abs() < 1e-5 && (hi - (yhat + half)).abs() < 1e-5,
            "{m}: {lo} {hi}"
        );
    }
    assert!(
        (a.pure_error_sd().unwrap() - 5f64.sqrt()).abs() < 1e-12,
        "pure error = the residual here"
    );
    assert!(a.model_p().is_some());
}

/// A saturated 2FI fit with coded values of 1e99 (an interaction column of 1e198): every
/// sum of squares of its ANOVA is finite. tests/fuzz.rs found this case: the unscaled
/// (X'X)^-1 entry of A*B underflowed to 0 and its partial sum of squares read 0/0 = NaN;
/// the QR of the unit-length columns keeps it representable.
#[test]
fn extreme_coded_values_give_a_finite_anova() {
    use gpudem::doe::fit::fit;
    use gpudem::doe::model::build_terms;
    let factors = vec!["A".to_string(), "B".to_string()];
    let terms = build_terms(&ModelSpec::parse("2fi"), &factors).unwrap();
    let x = vec![
        vec![-1.0, 1e99],
        vec![1e99, 0.0],
        vec![1e99, 1e99],
        vec![-1.0, 0.0],
    ];
    let y = [-1.0, -1.0, 0.0, -1.0];
    match fit(&factors, &terms, &x, &y) {
        Ok(f) => {
            for row in &f.anova {
                assert!(row.ss.is_finite(), "{}: SS {}", row.source, row.ss);
                assert!(
                    row.ms.is_none_or(f64::is_finite),
                    "{}: MS {:?}",
                    row.source,
                    row.ms
                );
            }
            for c in &f.coefficients {
                assert!(c.estimate.is_finite(), "{}: {}", c.term, c.estimate);
            }
        }
        Err(e) => panic!("a full-rank design was refused: {e}"),
    }
}
