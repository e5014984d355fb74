//! The CPU reference's candidate list (`cpu::pairs`) is a cache: a result must not depend
//! on its skin or on when it is rebuilt.

use gpudem::config::Config;
use gpudem::parity;
use std::path::Path;

/// A pour of 300 paper-config clumps stepped 400 times with three skins (0: a rebuild at
/// nearly every step; 0.3 r_max, the default; 1.0 r_max): bodies (position, velocity,
/// orientation, angular velocity) and contact history bitwise equal. Three seeds. The
/// build counts must differ, or the skins did not take effect.
#[test]
fn the_result_does_not_depend_on_the_skin() {
    let cfg = Config::load(Path::new("configs/ginseng_repose.toml")).expect("paper config");
    for seed in 1..=3 {
        let start = parity::pour_state(&cfg, 300, seed).expect("pour");
        let runs: Vec<gpudem::state::World> = [0.0f32, 0.3, 1.0]
            .iter()
            .map(|&f| {
                let mut w = start.clone();
                w.candidates.skin_fraction = f;
                for _ in 0..400 {
                    w.step().expect("stable");
                }
                w
            })
            .collect();
        let builds: Vec<u64> = runs.iter().map(|w| w.candidates.builds).collect();
        assert!(
            builds[0] > builds[1] && builds[1] > builds[2],
            "seed {seed}: builds {builds:?}"
        );
        assert!(runs[0].contacts > 0, "seed {seed}: the pour must touch");
        for w in &runs[1..] {
            for (a, b) in runs[0].bodies.iter().zip(&w.bodies) {
                assert_eq!(
                    (a.pos, a.vel, a.q, a.w_body),
                    (b.pos, b.vel, b.q, b.w_body),
                    "seed {seed}"
                );
            }
            let mut ha: Vec<_> = runs[0].history.iter().collect();
            let mut hb: Vec<_> = w.history.iter().collect();
            ha.sort_by_key(|e| *e.0);
            hb.sort_by_key(|e| *e.0);
            assert_eq!(ha, hb, "seed {seed}: contact history");
        }
    }
}
