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

/// The quick rig's fill (the factory inserting seeds, whose pairs are appended to the list
/// between builds) stepped 12,000 times, until seeds have landed, with skins 0 and
/// 0.8 r_max: bodies and history bitwise equal, and the list was appended to, not only
/// rebuilt. Not a test of the append's pairs (`appended_spheres_add_their_own_pairs` is):
/// a new seed falls more than half the skin, and so triggers a full build, long before it
/// meets anything (measured: with the append's pairs dropped this test still passes, at
/// skins up to 4 r_max).
#[test]
fn a_filling_rig_does_not_depend_on_the_skin() {
    let cfg = Config::load(Path::new("configs/ginseng_repose_quick.toml")).expect("quick config");
    let fill = |skin_fraction: f32| {
        let mut rig = gpudem::scene::rig::build(&cfg, 2).expect("rig");
        rig.world.candidates.skin_fraction = skin_fraction;
        for _ in 0..12000 {
            rig.factory.update(&mut rig.world).expect("factory");
            rig.world.step().expect("stable");
        }
        rig.world
    };
    let (a, b) = (fill(0.0), fill(0.8));
    assert!(a.bodies.len() > 20, "the factory must have placed seeds");
    assert!(
        a.contacts > 20,
        "the seeds must have landed: {} contacts",
        a.contacts
    );
    assert!(b.candidates.appends > 0, "no append was exercised");
    assert_eq!(a.bodies.len(), b.bodies.len());
    for (x, y) in a.bodies.iter().zip(&b.bodies) {
        assert_eq!((x.pos, x.vel, x.q, x.w_body), (y.pos, y.vel, y.q, y.w_body));
    }
    let mut ha: Vec<_> = a.history.iter().collect();
    let mut hb: Vec<_> = b.history.iter().collect();
    ha.sort_by_key(|e| *e.0);
    hb.sort_by_key(|e| *e.0);
    assert_eq!(ha, hb, "contact history");
}
