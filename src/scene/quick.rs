//! The quick profile: one scaled lifting-cylinder rig shared by `calibrate --profile
//! quick`, `diagnose --profile quick` (at the model's own condition; other diameters scale
//! from it) and `configs/ginseng_repose_quick.toml`, so that a quick figure means one rig.
//!
//! 100 seeds in a 16.3 mm x 48.5 mm cylinder (the paper's 33 x 98 mm scaled by 0.49, so
//! that the fill stands about as high relative to the bore), a 0.12 m plate, at most 3 s
//! simulated. Measured replicate spread of one run (the main job's quick calibration, CPU
//! reference): 3.6 deg for the angle and 8.4 kg/m^3 for the bulk-density test (pure-error
//! standard deviations of 46 CCD runs); at the calibrated optimum its fill read
//! 437 +/- 13 kg/m^3 where the bulk-density test read 513 with the same parameters: the
//! narrow bore's walls loosen the bed by about 15 %.

use crate::config::SceneFile;

/// The quick rig's dimensions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuickRig {
    /// Seeds poured.
    pub seeds: u32,
    /// Inner diameter of the cylinder, m.
    pub diameter: f64,
    /// Height of the cylinder, m.
    pub height: f64,
    /// Side of the plate, m.
    pub plate: f64,
    /// Simulated-time limit, s (a config's smaller limit is kept).
    pub max_time: f64,
}

/// The quick profile's rig.
pub const QUICK_RIG: QuickRig = QuickRig {
    seeds: 100,
    diameter: 0.0163,
    height: 0.0485,
    plate: 0.12,
    max_time: 3.0,
};

/// Give a scene the quick rig (its lifting cylinder only: a bulk-density rig of the
/// calibration is left as configured).
pub fn apply(s: &mut SceneFile) {
    s.rig.factory.count = QUICK_RIG.seeds;
    s.rig.cylinder_inner_diameter = QUICK_RIG.diameter;
    s.rig.cylinder_height = QUICK_RIG.height;
    s.rig.plate_size = QUICK_RIG.plate;
    s.simulation.max_time = s.simulation.max_time.min(QUICK_RIG.max_time);
}
