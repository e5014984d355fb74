//! A run's bed as a dump (`measurement.dumps`), and a run started from a dump instead of a
//! pour (`rig.factory.packing`): the cross-code comparison's way of giving two codes one
//! packing (benches/peers). On the 30-seed fixture with one-sphere seeds of one size.

use std::path::{Path, PathBuf};
use std::process::Command;

fn fixture() -> String {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/tiny_calibration.toml"
    ))
    .unwrap();
    let one = |t: String, from: &str, to: &str| {
        assert!(t.contains(from), "the fixture no longer has `{from}`");
        t.replacen(from, to, 1)
    };
    let t = one(text, "spheres_per_seed = 5", "spheres_per_seed = 1");
    let t = one(
        t,
        "[effects.size_distribution]\nenabled = true",
        "[effects.size_distribution]\nenabled = false",
    );
    one(t, "[measurement]\n", "[measurement]\ndumps = true\n")
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("gpudem-packing-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn gpudem(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_gpudem"))
        .args(args)
        .output()
        .unwrap()
}

fn run(cfg: &Path, seed: &str, out: &Path) -> serde_json::Value {
    let o = gpudem(&[
        "run",
        cfg.to_str().unwrap(),
        "--seed",
        seed,
        "--backend",
        "cpu",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// (x, y, z, radius) per line of a dump written by gpudem.
fn atoms(dump: &Path) -> Vec<[f64; 4]> {
    let text = std::fs::read_to_string(dump).unwrap();
    let start = text
        .find("ITEM: ATOMS id mol type x y z radius mass\n")
        .unwrap();
    text[start..]
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<f64> = l.split_whitespace().map(|v| v.parse().unwrap()).collect();
            [f[3], f[4], f[5], f[6]]
        })
        .collect()
}

#[test]
fn a_run_dumps_its_bed_and_a_run_from_that_packing_keeps_it() {
    let dir = scratch("roundtrip");
    let cfg = dir.join("poured.toml");
    std::fs::write(&cfg, fixture()).unwrap();
    // Seed 2 here, seed 1 below: a run that poured instead of placing the packing would
    // make another bed.
    let a = run(&cfg, "2", &dir.join("a"));
    let (fill, fin) = (dir.join("a/fill.dump"), dir.join("a/final.dump"));

    // measure-pile reads the dumps as the run read its bed: the same views of the same
    // positions (printed at f32's round-trip precision) give the same angle, and the fill
    // dump's masses give the run's bulk density.
    let m = |dump: &Path| -> serde_json::Value {
        let o = gpudem(&[
            "measure-pile",
            dump.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--json",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_slice(&o.stdout).unwrap()
    };
    let (mf, mp) = (m(&fill), m(&fin));
    let angle = a["repose_angle_deg"].as_f64().unwrap();
    let read = mp["repose_angle_deg"].as_f64().unwrap();
    assert!(
        (read - angle).abs() < 1e-6,
        "final.dump reads {read} deg, the run {angle}"
    );
    let bulk = a["bulk_density_kg_m3"].as_f64().unwrap();
    let read = mf["fill"]["bulk_density_kg_m3"].as_f64().unwrap();
    // f32 masses summed in another order: 1e-6 relative.
    assert!(
        (read - bulk).abs() < 1e-6 * bulk,
        "fill.dump reads {read}, the run {bulk}"
    );
    assert_eq!(atoms(&fill).len(), 30);

    // A run from the fill dump: every sphere placed at once, at rest where the dump has
    // it. A dump holds no contact history, so the bed sinks a little until its tangential
    // springs carry it again (measured: at most 0.07 radii); a quarter radius allows for
    // that, and a pour from the region above would move every sphere by centimetres.
    let from = dir.join("from_packing.toml");
    let text = fixture().replacen(
        "[rig.factory]\n",
        &format!("[rig.factory]\npacking = {:?}\n", fill.to_str().unwrap()),
        1,
    );
    std::fs::write(&from, text).unwrap();
    let b = run(&from, "1", &dir.join("b"));
    assert_eq!(b["seeds_placed"].as_u64(), Some(30), "{b}");
    let (before, after) = (atoms(&fill), atoms(&dir.join("b/fill.dump")));
    assert_eq!(after.len(), before.len());
    let mut worst = 0.0f64;
    for (p, q) in before.iter().zip(&after) {
        assert_eq!(p[3], q[3], "radius");
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        worst = worst.max(d / p[3]);
    }
    eprintln!("largest displacement while the packing settled: {worst} radii");
    assert!(
        worst < 0.25,
        "a sphere moved {worst} radii while the packing settled"
    );
    let (ha, hb) = (
        a["fill_height_m"].as_f64().unwrap(),
        b["fill_height_m"].as_f64().unwrap(),
    );
    // The fill height is read from the top spheres (radius 2.57 mm), which sank with the bed.
    assert!(
        (ha - hb).abs() < 0.25 * 2.57e-3,
        "fill heights {ha} and {hb} m"
    );
    // The packing's contents are part of the config's identity (as a mesh's are): the
    // same config text over another bed is another model.
    let hash = || gpudem::config::Config::load(&from).unwrap().hash_hex();
    let before = hash();
    assert_eq!(b["config_hash"].as_str(), Some(before.as_str()));
    std::fs::copy(&fin, &fill).unwrap();
    assert_ne!(
        hash(),
        before,
        "the hash did not follow the packing's contents"
    );
}

#[test]
fn a_packing_the_model_cannot_take_is_refused_by_field() {
    let dir = scratch("refused");
    let dump = dir.join("bed.dump");
    let line = |k: usize, z: f64| format!("{k} 1 1 0.0 0.0 {z} 0.0019590 1e-5\n");
    let mut text = "ITEM: TIMESTEP\n0\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\nITEM: ATOMS id mol type x y z radius mass\n".to_string();
    text += &line(1, 0.002);
    text += &line(2, 0.006);
    std::fs::write(&dump, &text).unwrap();
    let cfg = |name: &str, edit: &dyn Fn(String) -> String| {
        let p = dir.join(name);
        let t = fixture().replacen(
            "[rig.factory]\n",
            &format!("[rig.factory]\npacking = {:?}\n", dump.to_str().unwrap()),
            1,
        );
        std::fs::write(&p, edit(t)).unwrap();
        p
    };
    let refused = |p: &Path, want: &[&str]| {
        let o = gpudem(&["run", p.to_str().unwrap(), "--backend", "cpu"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "accepted: {err}");
        for w in want {
            assert!(err.contains(w), "`{w}` not in: {err}");
        }
    };
    // Clumps: a dump has no orientations.
    let five = cfg("five.toml", &|t| {
        t.replacen("spheres_per_seed = 1", "spheres_per_seed = 5", 1)
    });
    refused(
        &five,
        &[
            "effects.shape.spheres_per_seed",
            "must be 1 with rig.factory.packing",
        ],
    );
    // Two spheres against the fixture's 30 seeds.
    let plain = cfg("plain.toml", &|t| t);
    refused(
        &plain,
        &[
            "rig.factory.packing",
            "holds 2 spheres",
            "rig.factory.count is 30",
        ],
    );
    // A sphere into the plate.
    std::fs::write(&dump, text.replace(" 0.002 ", " 0.0010 ")).unwrap();
    let counted = cfg("counted.toml", &|t| {
        t.replacen("count = 30", "count = 2", 1)
    });
    refused(&counted, &["sphere 1", "overlaps the plate"]);
}
