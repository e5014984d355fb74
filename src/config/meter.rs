//! `[meter]`: a cell-wheel (type-hole) seed-metering device for single-seed sowing, the
//! machine the calibrated seeds are for (issue 16). Its walls are `[[geometry.meshes]]`
//! (the turning wheel named by `meter.wheel`, and a fixed housing: hopper, guard, side
//! plates), made by `gpudem meter-geometry` from these dimensions; this section also says
//! where the cells are and how the run counts them.
//!
//! Angles (`_deg`) are measured about the wheel's axis from the top of the wheel (the
//! direction against gravity), positive in the wheel's sense of rotation (right-handed
//! about its motion's axis): a cell at 0 deg is at the top, one at 180 deg at the bottom.

use serde::{Deserialize, Serialize};

/// The seed meter of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Meter {
    /// The `[[geometry.meshes]]` entry that is the cell wheel; its motion must be a
    /// `rotate` about a horizontal axis at a positive rpm (its centre is the wheel's).
    pub wheel: String,
    /// The `[[geometry.meshes]]` entry that is the fixed housing (guard, throat, hopper,
    /// side plates); `gpudem meter-geometry` writes it with the wheel.
    pub housing: String,
    /// Outer radius of the wheel's rim, m.
    pub wheel_radius: f64,
    /// Width of the rim along the axis, m (the housing's side plates are its faces).
    pub wheel_width: f64,
    /// Cells, evenly spaced round the rim.
    pub cells: u32,
    /// A cell's length along the rim, m (rectangular pocket, its end walls parallel).
    pub cell_length: f64,
    /// A cell's width across the rim (along the axis), m.
    pub cell_width: f64,
    /// A cell's depth below the rim (at its middle), m.
    pub cell_depth: f64,
    /// A 45 deg chamfer on each cell's trailing edge (the end wall that the rim carries
    /// last), m: the wall's top this much lower, cut at 45 deg back to the rim.
    /// A seed lying over the edge, half in the pocket, is then lifted out by the
    /// strike-off instead of hooked on the edge. Default 0: a square edge.
    #[serde(default, skip_serializing_if = "super::effects::is_zero")]
    pub cell_chamfer: f64,
    /// Where cell 0's middle is before the wheel turns, degrees.
    #[serde(default)]
    pub first_cell_deg: f64,
    /// The hopper's throat over the rim: where its upstream and downstream walls meet the
    /// rim (the downstream wall's lower edge strikes off what stands above a cell),
    /// degrees; the first is below the second.
    pub fill_zone_deg: [f64; 2],
    /// Where the guard ends and a cell lets its seeds fall, degrees (after the fill zone,
    /// within one turn of its start).
    pub release_deg: f64,
    /// Gap between the rim and the guard, and between the rim and the hopper's walls, m
    /// (below the smallest sphere's diameter, so that no seed rides in it).
    pub guard_clearance: f64,
    /// Height of the throat's vertical walls above the rim's top, m.
    pub hopper_throat_height: f64,
    /// Height of the hopper's flared part above the throat, m.
    pub hopper_height: f64,
    /// Width of the hopper's top along the axis, m.
    pub hopper_top_width: f64,
    /// How far the hopper's top reaches beyond the throat upstream and downstream, m.
    pub hopper_flare: f64,
    /// Gap between the rim and the strike-off's foot (the edge where the throat's
    /// downstream wall meets the guard), m (default: `guard_clearance`). Wider than the
    /// guard's, the guard narrows from it to its own over `guard_lead_in_deg`, pressing a
    /// seed that stands proud of its cell down into it instead of catching it on an edge.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strike_off_clearance: Option<f64>,
    /// The arc over which the guard narrows from `strike_off_clearance` to
    /// `guard_clearance`, degrees from the fill zone's end (default 0: no lead-in).
    #[serde(default, skip_serializing_if = "super::effects::is_zero")]
    pub guard_lead_in_deg: f64,
    /// Height of the strike-off ramp at the foot of the throat's downstream wall, m:
    /// it rises from the strike-off's foot at the fill zone's end, then the wall is vertical
    /// (at most half the way to the throat's top). Default 0.004; 0 = no ramp (a vertical
    /// wall).
    #[serde(
        default = "default_strike_off_rise",
        skip_serializing_if = "is_default_strike_off_rise"
    )]
    pub strike_off_rise: f64,
    /// Angle of the strike-off ramp to the rim's direction of travel at the fill zone's
    /// end, degrees (default 45): the ramp turns what stands above a cell up and back into
    /// the hopper; at least 10 deg steeper than the rim there, so that it rises.
    #[serde(
        default = "default_strike_off_angle",
        skip_serializing_if = "is_default_strike_off_angle"
    )]
    pub strike_off_angle_deg: f64,
    /// The seeds poured into the hopper.
    pub factory: MeterFactory,
    /// Simulated time after the factory's last seed before cells are counted, s: a cell
    /// is counted when it enters the fill zone after it and then reaches the release
    /// point.
    pub settle_time: f64,
    /// Cells counted; the run ends when this many have passed the release point (and
    /// their seeds have reached the belt), or is not valid at `simulation.max_time`.
    pub cells_counted: u32,
    /// A seed whose contact forces sum to more than this is crushed, N: it is taken out
    /// of the meter and counted as damaged. The walls are rigid and the wheel's motion is
    /// prescribed, so a seed wedged between the wheel and the housing is squeezed without
    /// bound (it would shoot out at tens of m/s); past a force whose Hertz overlap is a
    /// sizeable part of a sphere's radius, the elastic model no longer describes the seed.
    pub crush_force: f64,
    /// Forward speed of the planter (the test bench's belt), m/s: spacings on the belt
    /// are read from the times and places the seeds reach it.
    pub forward_speed: f64,
    /// Height of the belt, m (z, below the wheel): a seed's spacing is read where it
    /// crosses this level, falling.
    pub belt_height: f64,
}

/// The hopper's fill.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MeterFactory {
    /// Seeds poured.
    pub count: u32,
    /// Seeds per second.
    pub rate: f64,
}

/// The strike-off ramp's height when not given, m (the first meters' fixed 4 mm).
pub const DEFAULT_STRIKE_OFF_RISE: f64 = 0.004;
/// The strike-off ramp's angle when not given, degrees (the first meters' fixed 45 deg).
pub const DEFAULT_STRIKE_OFF_ANGLE_DEG: f64 = 45.0;

fn default_strike_off_rise() -> f64 {
    DEFAULT_STRIKE_OFF_RISE
}

fn default_strike_off_angle() -> f64 {
    DEFAULT_STRIKE_OFF_ANGLE_DEG
}

// Not serialised at their defaults, so that the meters written before these were
// config keep their identity (`Config::hash_hex`).
fn is_default_strike_off_rise(v: &f64) -> bool {
    *v == DEFAULT_STRIKE_OFF_RISE
}

fn is_default_strike_off_angle(v: &f64) -> bool {
    *v == DEFAULT_STRIKE_OFF_ANGLE_DEG
}

impl Meter {
    /// Angle of the rim a cell's length spans, half of it, rad (the pocket's end walls
    /// meet the rim at its middle +/- this).
    pub fn cell_half_angle(&self) -> f64 {
        (0.5 * self.cell_length / self.wheel_radius)
            .clamp(-1.0, 1.0)
            .asin()
    }

    /// The gap between the rim and the strike-off's foot, m.
    pub fn strike_off_gap(&self) -> f64 {
        self.strike_off_clearance.unwrap_or(self.guard_clearance)
    }

    /// Angle of the rim from a cell's middle back to where its opening starts behind it
    /// (its trailing edge: where the chamfer meets the rim), rad. In the cell's frame
    /// (along its middle radius h, along the rim t) the chamfer runs at 45 deg from the
    /// trailing wall's top, (t, h) = (-L/2, R cos b - c), to the rim's circle t^2 + h^2 =
    /// R^2, at t = -L/2 - d: 2 d^2 + 2 d (L/2 + R cos b - c) + c^2 - 2 R c cos b = 0.
    pub fn cell_trailing_angle(&self) -> f64 {
        let r = self.wheel_radius;
        let hl = 0.5 * self.cell_length;
        let c = self.cell_chamfer;
        let d = if c > 0.0 {
            let top = r * self.cell_half_angle().cos();
            let b = 2.0 * (hl + top - c);
            let q = c * c - 2.0 * top * c;
            (-b + (b * b - 8.0 * q).max(0.0).sqrt()) / 4.0
        } else {
            0.0
        };
        ((hl + d) / r).clamp(-1.0, 1.0).asin()
    }
}
