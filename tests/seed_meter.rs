//! The seed meter (issue 16): `[meter]` refused field by field, the shipped STL files are
//! the generator's output, the quick meter runs end to end and its figures are those of
//! its own per-cell counts and belt spacings, cells pass the release point in order at the
//! wheel's pitch, and a wheel-speed sweep goes through `doe run` with its chart.

use gpudem::config::Config;
use std::path::{Path, PathBuf};
use std::process::Command;

const QUICK: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/seed_meter_quick.toml");
const FULL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/seed_meter.toml");

fn gpudem() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gpudem"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpudem-meter-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The quick meter's text with its geometry files named by absolute path (so that a copy
/// elsewhere reads the shipped ones) and `edits` (old, new) applied.
fn quick_text(edits: &[(&str, &str)]) -> String {
    let geo = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/geometry/");
    let mut t = std::fs::read_to_string(QUICK)
        .unwrap()
        .replace("file = \"geometry/", &format!("file = \"{geo}"));
    for (old, new) in edits {
        assert!(t.contains(old), "the quick meter has no {old:?}");
        t = t.replacen(old, new, 1);
    }
    t
}

fn write(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("meter.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// `gpudem doe run DESIGN --scene CFG` on the CPU reference (2 threads) into `out`, which
/// must succeed.
fn doe_run(design: &Path, cfg: &Path, out: &Path) {
    let o = gpudem()
        .args(["doe", "run"])
        .arg(design)
        .arg("--scene")
        .arg(cfg)
        .args(["--backend", "cpu", "--threads", "2", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn meter_sections_are_refused_with_their_field_value_and_rule() {
    let cases: [(&[(&str, &str)], &str); 17] = [
        (
            &[("gravity = [0.0, 0.0, -9.81]", "gravity = [0.0, 1.0, -9.81]")],
            "simulation.gravity = [0.0, 1.0, -9.81]: a seed meter needs gravity along -z",
        ),
        (
            &[("wheel = \"wheel\"\nhousing", "wheel = \"rotor\"\nhousing")],
            "meter.wheel = \"rotor\": must name a [[geometry.meshes]] entry",
        ),
        (
            &[("rpm = 30.0", "rpm = -30.0")],
            "geometry.meshes[0].motion.rpm = -30: must be > 0",
        ),
        (
            &[("axis = [1.0, 0.0, 0.0]", "axis = [0.0, 0.0, 1.0]")],
            "geometry.meshes[0].motion.axis = [0.0, 0.0, 1.0]: must be along x or y and square to gravity",
        ),
        (
            &[("release_deg = 180.0", "release_deg = 10.0")],
            "meter.release_deg = 10: must lie after the fill zone's end",
        ),
        (
            &[(
                "fill_zone_deg = [-50.0, 20.0]",
                "fill_zone_deg = [20.0, -50.0]",
            )],
            "meter.fill_zone_deg = [20.0, -50.0]",
        ),
        (
            &[("guard_clearance = 0.001", "guard_clearance = 0.002")],
            "meter.guard_clearance = 0.002: must be below half the thinnest seed",
        ),
        (
            &[("cell_width = 0.0075", "cell_width = 0.03")],
            "meter.cell_width = 0.03: must be below the rim's width",
        ),
        (
            &[("cells = 12", "cells = 30")],
            "meter.cells = 30: too many",
        ),
        (
            &[("belt_height = 0.030", "belt_height = 0.06")],
            "meter.belt_height = 0.06: must be below the wheel's bottom",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nstrike_off_angle_deg = 5.0",
            )],
            "meter.strike_off_angle_deg = 5: must be within 10-80 deg of the rim's direction of travel",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nstrike_off_angle_deg = 25.0",
            )],
            "meter.strike_off_angle_deg = 25: must be at least 10 deg above the fill zone's end (20 deg)",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nstrike_off_rise = -0.001",
            )],
            "meter.strike_off_rise = -0.001: must be >= 0",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\ncell_chamfer = 0.005",
            )],
            "meter.cell_chamfer = 0.005: must be below the cell's depth (0.0045 m)",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nstrike_off_clearance = 0.003\nguard_lead_in_deg = 10.0",
            )],
            "meter.strike_off_clearance = 0.003: must be at least the guard's clearance (0.001 m) and below the thinnest seed (0.00248 m)",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nstrike_off_clearance = 0.002",
            )],
            "meter.guard_lead_in_deg = 0: must be > 0 when the strike-off's gap is wider than the guard's",
        ),
        (
            &[(
                "cells_counted = 12",
                "cells_counted = 12\nguard_lead_in_deg = 170.0",
            )],
            "meter.guard_lead_in_deg = 170: must be within 0-90 deg",
        ),
    ];
    let dir = tmp("refused");
    for (edits, want) in cases {
        let err = Config::load(&write(&dir, &quick_text(edits)))
            .expect_err(want)
            .to_string();
        assert!(err.contains(want), "{want}\n  got: {err}");
    }
    // The shipped configs are valid.
    for c in [QUICK, FULL] {
        Config::load(Path::new(c)).unwrap_or_else(|e| panic!("{c}: {e}"));
    }
    // Calibrate refuses a meter (it works on the rig's test).
    let out = gpudem().args(["calibrate", QUICK]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("a seed-meter scene"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// The STL files under configs/geometry are what `gpudem meter-geometry` writes for the
/// shipped configs; a config whose cells differ from the files is told so.
#[test]
fn the_shipped_geometry_is_the_generators_output() {
    for c in [QUICK, FULL] {
        let out = gpudem()
            .args(["meter-geometry", c, "--check"])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{c}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let dir = tmp("stale");
    let p = write(
        &dir,
        &quick_text(&[("cell_depth = 0.0045", "cell_depth = 0.004")]),
    );
    let out = gpudem()
        .args(["meter-geometry", p.to_str().unwrap(), "--check"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("seed_meter_wheel.stl"));
    // Written afresh into a folder of its own, the files are then the check's answer.
    let text = std::fs::read_to_string(QUICK)
        .unwrap()
        .replace("file = \"geometry/", "file = \"geo/");
    let p = write(&dir, &text);
    let made = gpudem()
        .args(["meter-geometry", p.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        made.status.success(),
        "{}",
        String::from_utf8_lossy(&made.stderr)
    );
    let check = gpudem()
        .args(["meter-geometry", p.to_str().unwrap(), "--check"])
        .output()
        .unwrap();
    assert!(check.status.success());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The quick meter end to end (about 30 s): 12 cells counted, passing the release point
/// one after the other (cell k, then k - 1: the cells' angles grow with k and the wheel
/// turns them towards larger angles) at the wheel's pitch in time, 60 / (rpm x cells) =
/// 1/6 s within one look of the meter (`run::METER_CHUNK` steps); the indices are the shares of the per-cell
/// counts and add up to 100 %; the spacing figures are those of the spacings reported.
#[test]
fn the_quick_meter_counts_its_cells_in_order() {
    let dir = tmp("quick");
    let out = gpudem()
        .args(["run", QUICK, "--backend", "cpu", "--json", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["valid"], true);
    assert_eq!(r["test"], "seed_meter");
    assert_eq!(r["cells_counted"], 12);
    let cells = r["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 12);
    let dt = r["time_step_s"].as_f64().unwrap();
    let pitch_t = 60.0 / (30.0 * 12.0);
    for w in cells.windows(2) {
        let (a, b) = (
            w[0]["cell"].as_u64().unwrap(),
            w[1]["cell"].as_u64().unwrap(),
        );
        assert_eq!(b, (a + 11) % 12, "{cells:?}");
        let gap = w[1]["time_s"].as_f64().unwrap() - w[0]["time_s"].as_f64().unwrap();
        assert!(
            (gap - pitch_t).abs() <= 50.0 * dt * 1.01,
            "{gap} vs {pitch_t}"
        );
    }
    let seeds: Vec<u32> = cells
        .iter()
        .map(|c| c["seeds"].as_u64().unwrap() as u32)
        .collect();
    let (q, mu, mi) = gpudem::run::cell_indices(&seeds);
    assert_eq!(r["qualified_index_percent"].as_f64().unwrap(), q);
    assert_eq!(r["multiple_index_percent"].as_f64().unwrap(), mu);
    assert_eq!(r["missing_index_percent"].as_f64().unwrap(), mi);
    assert!((q + mu + mi - 100.0).abs() < 1e-9);
    // Where the misses arise: each cell's pocket was looked into before the strike-off on
    // the same turn (a pocket holds one or two seeds' centres, never none in every cell of
    // a run whose cells mostly carry one), and the summary is the share found empty there.
    let before: Vec<u64> = cells
        .iter()
        .map(|c| c["seeds_before_strike_off"].as_u64().unwrap())
        .collect();
    assert!(before.iter().all(|n| *n <= 3), "{before:?}");
    let filled = before.iter().filter(|n| **n > 0).count();
    let carried_one = seeds.iter().filter(|n| **n > 0).count();
    assert!(filled * 2 >= carried_one, "{before:?} against {seeds:?}");
    let empty = 100.0 * (12 - filled) as f64 / 12.0;
    assert_eq!(
        r["missing_before_strike_off_percent"].as_f64().unwrap(),
        empty
    );
    // Every seed a counted cell carried reached the belt (or is reported as not).
    let carried: u32 = seeds.iter().sum();
    let landed = r["seeds_on_belt"].as_u64().unwrap() as u32;
    assert_eq!(
        landed + r["seeds_not_landed"].as_u64().unwrap() as u32,
        carried
    );
    let sp: Vec<f64> = r["spacings_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(sp.len() as u32, landed.saturating_sub(1));
    let xref = r["theoretical_spacing_m"].as_f64().unwrap();
    assert!((xref - 0.5 * 60.0 / (30.0 * 12.0)).abs() < 1e-6, "{xref}");
    let (cv, m2, miss) = gpudem::run::spacing_figures(&sp, xref);
    assert_eq!(r["spacing_cv_percent"].as_f64(), cv);
    assert_eq!(r["spacing_multiple_percent"].as_f64().unwrap(), m2);
    assert_eq!(r["spacing_miss_percent"].as_f64().unwrap(), miss);
    // Seeds are conserved: on the belt, in the meter, crushed, or released uncounted.
    let placed = r["seeds_placed"].as_u64().unwrap();
    let acc = [
        "seeds_on_belt",
        "seeds_in_meter",
        "seeds_crushed",
        "seeds_released_uncounted",
    ]
    .iter()
    .map(|k| r[*k].as_u64().unwrap())
    .sum::<u64>();
    assert_eq!(acc, placed, "{r}");
    // The side view.
    let png = image::open(dir.join("meter_side.png")).expect("meter_side.png");
    assert!(png.width() == 800 && png.height() > 400);
    let _ = std::fs::remove_dir_all(&dir);
}

/// A two-row wheel-speed sweep through `doe run` (counting two cells each): the design
/// comes back with the meter's four responses and a chart.
#[test]
fn a_wheel_speed_sweep_runs_through_doe_run_with_its_chart() {
    let dir = tmp("sweep");
    let cfg = write(
        &dir,
        &quick_text(&[
            ("cells_counted = 12", "cells_counted = 2"),
            ("settle_time = 0.3 ", "settle_time = 0.1 "),
        ]),
    );
    let design = dir.join("sweep.csv");
    std::fs::write(
        &design,
        "run,geometry.meshes.wheel.motion.rpm\n1,40\n2,60\n",
    )
    .unwrap();
    doe_run(&design, &cfg, &dir.join("out"));
    let text = std::fs::read_to_string(dir.join("out/design_results.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "qualified_index_percent",
        "multiple_index_percent",
        "missing_index_percent",
        "spacing_cv_percent",
    ] {
        assert!(head.contains(&col), "{head:?}");
    }
    let q = head
        .iter()
        .position(|h| *h == "qualified_index_percent")
        .unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    for row in &rows {
        let v: f64 = row[q].parse().unwrap();
        // Two cells: 0, 50 or 100 %.
        assert!([0.0, 50.0, 100.0].contains(&v), "{row:?}");
    }
    assert!(dir.join("out/responses.png").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A design column that is one of the meter's dimensions (here the strike-off ramp's
/// angle, a field the shipped meters leave at its default) regenerates the meter's STL
/// files per row: each row runs on the generator's output for its own value, under
/// OUT/geometry/, and the rows are different scenes.
#[test]
fn a_geometry_column_of_doe_run_regenerates_the_meter_per_row() {
    let dir = tmp("geometry_rows");
    let cfg = write(
        &dir,
        &quick_text(&[
            ("cells_counted = 12", "cells_counted = 1"),
            ("settle_time = 0.3 ", "settle_time = 0.1 "),
        ]),
    );
    let design = dir.join("rows.csv");
    std::fs::write(&design, "run,meter.strike_off_angle_deg\n1,45\n2,35\n").unwrap();
    doe_run(&design, &cfg, &dir.join("out"));
    let base = Config::load(&cfg).unwrap();
    let mut want: Vec<Vec<u8>> = ["45", "35"]
        .iter()
        .map(|a| {
            let c = base
                .with_settings(&[format!("meter.strike_off_angle_deg={a}")])
                .unwrap();
            gpudem::scene::meter::geometry_files(&c).unwrap().1
        })
        .collect();
    assert_ne!(want[0], want[1], "the angle changes the housing");
    let mut got: Vec<Vec<u8>> = std::fs::read_dir(dir.join("out/geometry"))
        .unwrap()
        .map(|e| std::fs::read(e.unwrap().path().join("housing.stl")).unwrap())
        .collect();
    want.sort();
    got.sort();
    assert_eq!(got, want, "one generated housing per row, the generator's");
    // Each row is its own scene (the config hash covers the generated files).
    let text = std::fs::read_to_string(dir.join("out/runs.jsonl")).unwrap();
    assert_eq!(text.lines().count(), 2);
    let hashes: std::collections::BTreeSet<String> = std::fs::read_dir(dir.join("out/runs"))
        .unwrap()
        .map(|e| {
            let r: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(e.unwrap().path().join("result.json")).unwrap(),
            )
            .unwrap();
            r["config_hash"].as_str().unwrap().to_string()
        })
        .collect();
    assert_eq!(hashes.len(), 2, "{hashes:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// benches/meter/compliant's scene is the shipped meter with a yielding housing and
/// nothing else changed (its runs are compared with the shipped meter's in
/// benches/meter/README.md): the same keys and values but its name, the same mesh files,
/// and the housing's `yield_force`.
#[test]
fn the_compliant_meter_is_the_shipped_one_with_a_yielding_housing() {
    let soft_path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/benches/meter/compliant/seed_meter_compliant.toml"
    );
    let shipped = Config::load(Path::new(FULL)).unwrap();
    let soft = Config::load(Path::new(soft_path)).unwrap();
    let (a, mut b) = (shipped.scene().clone(), soft.scene().clone());
    assert_eq!(b.geometry.meshes.len(), a.geometry.meshes.len());
    for (x, y) in a.geometry.meshes.iter().zip(b.geometry.meshes.iter_mut()) {
        let real = |c: &Config, f: &str| std::fs::canonicalize(c.resolve(f)).unwrap();
        assert_eq!(real(&shipped, &x.file), real(&soft, &y.file), "{}", x.name);
        y.file = x.file.clone();
    }
    let housing = b
        .geometry
        .meshes
        .iter_mut()
        .find(|m| m.name == "housing")
        .unwrap();
    assert_eq!(housing.yield_force, Some(0.1));
    housing.yield_force = None;
    b.name = a.name.clone();
    assert_eq!(a, b);
}
