//! Replicates are independent (issue 14, item 6): the factory of each run seed draws its
//! own sizes, places and orientations, with nothing shared between seeds, for the seed
//! pairs the chains use (consecutive replicates, conditions 1000 apart, diagnose's
//! reference set 500000 apart).

use gpudem::config::Config;

/// The first `n` seeds a rig's factory inserts: (x, y, z, mass) of each.
fn insertions(seed: u64, n: usize) -> Vec<[f64; 4]> {
    // The region as wide as the bore (0.0165 m): nothing is stepped here, so the inserted
    // seeds stay where they were placed and the default region (a seed size narrower)
    // would hold fewer than `n` of them.
    let cfg = Config::embedded_default()
        .modified(|s| s.rig.factory.region_radius = Some(0.0165))
        .unwrap();
    let mut rig = gpudem::scene::rig::build(&cfg, seed).unwrap();
    let mut out = Vec::new();
    while rig.world.bodies.len() < n {
        assert!(
            !rig.factory.finished(),
            "the factory gave up after {} seeds: its region cannot hold {n} unmoving seeds",
            rig.world.bodies.len()
        );
        rig.factory.update(&mut rig.world).unwrap();
        // Only the clock matters here (the factory inserts by time); the seeds are far
        // apart in the region and fall freely.
        rig.world.time += f64::from(rig.world.dt) * 10.0;
    }
    for b in rig.world.bodies.iter().take(n) {
        let t = &rig.world.templates[b.template as usize];
        out.push([
            f64::from(b.pos.x),
            f64::from(b.pos.y),
            f64::from(b.pos.z),
            t.mass,
        ]);
    }
    out
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// For independent streams the correlation of 100 draws has a standard deviation of
/// 1/sqrt(100) = 0.1; |r| > 0.35 (3.5 sigma, p = 5e-4 each, 1 % over the 20 checks) would
/// mean the seeds share their draws. Identical streams give r = 1 (and fail the first check).
#[test]
fn factory_streams_of_the_chains_seed_pairs_are_uncorrelated() {
    let n = 100;
    let pairs = [(1u64, 2u64), (2, 3), (1, 1001), (1, 500_001), (7, 8)];
    let mut worst = (0.0f64, String::new());
    for (a, b) in pairs {
        let (sa, sb) = (insertions(a, n), insertions(b, n));
        assert_ne!(sa, sb, "seeds {a} and {b} inserted the same seeds");
        for (q, name) in ["x", "y", "z", "mass"].iter().enumerate() {
            let xa: Vec<f64> = sa.iter().map(|s| s[q]).collect();
            let xb: Vec<f64> = sb.iter().map(|s| s[q]).collect();
            let r = pearson(&xa, &xb);
            if r.abs() > worst.0 {
                worst = (r.abs(), format!("seeds {a}/{b} {name}: r = {r:.3}"));
            }
            assert!(
                r.abs() < 0.35,
                "seeds {a} and {b}: {name} correlated, r = {r:.3}"
            );
        }
    }
    eprintln!("largest |r|: {}", worst.1);
}
