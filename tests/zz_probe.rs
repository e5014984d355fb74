//! TEMPORARY probe (not committed): where the resting fill's kinetic energy sits.
use gpudem::config::Config;
use std::path::Path;

#[test]
#[ignore]
fn probe_fill_energy() {
    let path = std::env::var("PROBE_CFG").unwrap();
    let cfg = Config::load(Path::new(&path)).unwrap();
    let mut rig = gpudem::scene::rig::build(&cfg, 2).unwrap();
    let ri = rig.inner_radius;
    let mut w = rig.take_world();
    let steps_per = (0.1 / f64::from(w.dt)) as usize;
    for k in 0..25 {
        for _ in 0..steps_per {
            rig.factory.update(&mut w).unwrap();
            w.step().unwrap();
        }
        let (mut tw, mut rw, mut ti, mut ri_, mut nw, mut ni) = (0.0, 0.0, 0.0, 0.0, 0, 0);
        let mut top = 0.0f64;
        for b in &w.bodies {
            let t = 0.5 * f64::from(b.mass) * f64::from(b.vel.length_squared());
            let r = b.kinetic_energy() - t;
            top = top.max(f64::from(b.pos.z));
            if b.pos.x.hypot(b.pos.y) > ri - 0.0045 {
                tw += t;
                rw += r;
                nw += 1;
            } else {
                ti += t;
                ri_ += r;
                ni += 1;
            }
        }
        let maxb = w
            .bodies
            .iter()
            .map(|b| b.kinetic_energy())
            .fold(0.0, f64::max);
        eprintln!(
            "t {:.1}: wall {nw} trans {:.2e} rot {:.2e} | interior {ni} trans {:.2e} rot {:.2e} | max {:.2e} top {:.1} mm",
            (k + 1) as f64 * 0.1,
            tw / nw.max(1) as f64,
            rw / nw.max(1) as f64,
            ti / ni.max(1) as f64,
            ri_ / ni.max(1) as f64,
            maxb,
            top * 1000.0
        );
    }
}
