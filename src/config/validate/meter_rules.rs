//! The rules of a `[meter]` section (a seed-metering device).

use super::{Checker, MAX_RIG_LENGTH, SceneFile};
use crate::config::MotionSpec;

/// Every rule of `s.meter` (none when the scene has no meter).
///
/// Long by design (about 220 lines), as `model_rules`: a flat list of independent rules,
/// each a few lines naming the field, the value and the rule, in the order of the
/// `[meter]` section; nothing in it branches on another rule's outcome.
pub(super) fn meter_rules(s: &SceneFile, c: &mut Checker) {
    let Some(m) = &s.meter else { return };
    if let Some(f) = &s.rig.factory.packing {
        c.fail(
            "rig.factory.packing",
            format!("{f:?}"),
            "applies to the rig's tests only, not to a seed meter (its hopper is filled by pouring)",
        );
    }
    let g = s.simulation.gravity;
    let g_len = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
    if !(g_len.is_finite() && g_len > 0.0 && g[0] == 0.0 && g[1] == 0.0 && g[2] < 0.0) {
        c.fail(
            "simulation.gravity",
            format!("{g:?}"),
            "a seed meter needs gravity along -z (it fills and empties its cells by it, and its belt is the level z = meter.belt_height)",
        );
    }
    // The wheel: a mesh turning about a horizontal axis at a positive rpm.
    match s.geometry.meshes.iter().position(|x| x.name == m.wheel) {
        None => c.fail(
            "meter.wheel",
            format!("{:?}", m.wheel),
            &format!(
                "must name a [[geometry.meshes]] entry (the scene has {})",
                if s.geometry.meshes.is_empty() {
                    "none".to_string()
                } else {
                    s.geometry
                        .meshes
                        .iter()
                        .map(|x| format!("{:?}", x.name))
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            ),
        ),
        Some(k) => {
            let at = format!("geometry.meshes[{k}].motion");
            match &s.geometry.meshes[k].motion {
                Some(MotionSpec::Rotate { axis, rpm, .. }) => {
                    if rpm.is_finite() && *rpm <= 0.0 {
                        c.fail(
                            &format!("{at}.rpm"),
                            rpm,
                            "must be > 0 for the meter's wheel (reverse its axis to reverse its sense)",
                        );
                    }
                    let a_len = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
                    if a_len > 0.0 && a_len.is_finite() && g_len > 0.0 && g_len.is_finite() {
                        let cos = (axis[0] * g[0] + axis[1] * g[1] + axis[2] * g[2]) / (a_len * g_len);
                        let along_xy = axis
                            .iter()
                            .enumerate()
                            .filter(|(i, x)| *i < 2 && x.abs() > 1e-9 * a_len)
                            .count()
                            == 1
                            && axis[2].abs() <= 1e-9 * a_len;
                        if cos.abs() > 1e-6 || !along_xy {
                            c.fail(
                                &format!("{at}.axis"),
                                format!("{axis:?}"),
                                "must be along x or y and square to gravity for the meter's wheel (the hopper's fill region is an axis-aligned box)",
                            );
                        }
                    }
                }
                _ => c.fail(
                    &at,
                    "(not a rotation)",
                    &format!(
                        "the meter's wheel {:?} must turn: motion = {{ kind = \"rotate\", axis, center, rpm }}",
                        m.wheel
                    ),
                ),
            }
        }
    }
    match s.geometry.meshes.iter().position(|x| x.name == m.housing) {
        None => c.fail(
            "meter.housing",
            format!("{:?}", m.housing),
            "must name a [[geometry.meshes]] entry (the fixed housing)",
        ),
        Some(k) if s.geometry.meshes[k].motion.is_some() => c.fail(
            &format!("geometry.meshes[{k}].motion"),
            "(given)",
            "the meter's housing stands still",
        ),
        Some(_) if m.housing == m.wheel => {
            c.fail("meter.housing", &m.housing, "must not be the wheel")
        }
        Some(_) => {}
    }
    for (f, v) in [
        ("meter.wheel_radius", m.wheel_radius),
        ("meter.wheel_width", m.wheel_width),
        ("meter.cell_length", m.cell_length),
        ("meter.cell_width", m.cell_width),
        ("meter.cell_depth", m.cell_depth),
        ("meter.guard_clearance", m.guard_clearance),
        ("meter.hopper_throat_height", m.hopper_throat_height),
        ("meter.hopper_height", m.hopper_height),
        ("meter.hopper_top_width", m.hopper_top_width),
        ("meter.hopper_flare", m.hopper_flare),
        ("meter.factory.rate", m.factory.rate),
        ("meter.crush_force", m.crush_force),
        ("meter.forward_speed", m.forward_speed),
        ("meter.belt_height", m.belt_height),
    ] {
        c.positive(f, v);
        if v.is_finite()
            && v > MAX_RIG_LENGTH
            && f != "meter.factory.rate"
            && f != "meter.crush_force"
        {
            c.fail(f, v, &format!("must be at most {MAX_RIG_LENGTH}"));
        }
    }
    c.non_negative("meter.settle_time", m.settle_time);
    c.finite("meter.first_cell_deg", m.first_cell_deg);
    if m.cells == 0 {
        c.fail("meter.cells", 0, "must be >= 1");
    }
    if m.cells_counted == 0 {
        c.fail("meter.cells_counted", 0, "must be >= 1");
    }
    if m.factory.count == 0 {
        c.fail("meter.factory.count", 0, "must be >= 1");
    }
    let r = m.wheel_radius;
    if m.cell_length.is_finite() && r.is_finite() && r > 0.0 {
        if m.cell_length >= r {
            c.fail(
                "meter.cell_length",
                m.cell_length,
                &format!("must be below the wheel's radius ({r} m)"),
            );
        } else if m.cells > 0 {
            let pitch = std::f64::consts::TAU / f64::from(m.cells);
            let opening = m.cell_half_angle() + m.cell_trailing_angle();
            if opening >= 0.8 * pitch {
                c.fail(
                    "meter.cells",
                    m.cells,
                    &format!(
                        "too many for cells {} m long on a {r} m rim: each takes {:.1} deg of the {:.1} deg between cells, and at least a fifth must be rim",
                        m.cell_length,
                        opening.to_degrees(),
                        pitch.to_degrees()
                    ),
                );
            }
        }
    }
    if m.cell_depth.is_finite() && r.is_finite() && m.cell_depth >= 0.5 * r {
        c.fail(
            "meter.cell_depth",
            m.cell_depth,
            &format!("must be below half the wheel's radius ({} m)", 0.5 * r),
        );
    }
    if m.cell_width.is_finite() && m.wheel_width.is_finite() && m.cell_width >= m.wheel_width {
        c.fail(
            "meter.cell_width",
            m.cell_width,
            &format!(
                "must be below the rim's width ({} m): the cell is a pocket in the rim",
                m.wheel_width
            ),
        );
    }
    if m.hopper_top_width.is_finite()
        && m.wheel_width.is_finite()
        && m.hopper_top_width < m.wheel_width
    {
        c.fail(
            "meter.hopper_top_width",
            m.hopper_top_width,
            &format!(
                "must be at least the rim's width ({} m): the hopper flares upwards",
                m.wheel_width
            ),
        );
    }
    let smallest = s.particles.thickness.min;
    if m.guard_clearance.is_finite() && m.guard_clearance >= 0.5 * smallest {
        c.fail(
            "meter.guard_clearance",
            m.guard_clearance,
            &format!(
                "must be below half the thinnest seed ({} m): a seed must not ride in the gap between rim and guard",
                0.5 * smallest
            ),
        );
    }
    c.non_negative("meter.cell_chamfer", m.cell_chamfer);
    if m.cell_chamfer.is_finite() && m.cell_depth.is_finite() && m.cell_chamfer >= m.cell_depth {
        c.fail(
            "meter.cell_chamfer",
            m.cell_chamfer,
            &format!(
                "must be below the cell's depth ({} m): it cuts the trailing wall's top edge",
                m.cell_depth
            ),
        );
    }
    if let Some(gap) = m.strike_off_clearance {
        let thinnest = s.particles.thickness.min;
        if !(gap.is_finite() && gap >= m.guard_clearance && gap < thinnest) {
            c.fail(
                "meter.strike_off_clearance",
                gap,
                &format!(
                    "must be at least the guard's clearance ({} m) and below the thinnest seed ({thinnest} m): a seed lying flat on the rim must not pass under the strike-off",
                    m.guard_clearance
                ),
            );
        } else if gap > m.guard_clearance && m.guard_lead_in_deg <= 0.0 {
            c.fail(
                "meter.guard_lead_in_deg",
                m.guard_lead_in_deg,
                "must be > 0 when the strike-off's gap is wider than the guard's: the guard narrows from one to the other over it",
            );
        }
    }
    let lead = m.guard_lead_in_deg;
    if !(lead.is_finite() && (0.0..=90.0).contains(&lead)) {
        c.fail("meter.guard_lead_in_deg", lead, "must be within 0-90 deg");
    } else if lead > 0.0
        && m.release_deg.is_finite()
        && m.fill_zone_deg[1].is_finite()
        && m.fill_zone_deg[1] + lead >= m.release_deg
    {
        c.fail(
            "meter.guard_lead_in_deg",
            lead,
            &format!(
                "must end before the release point ({} deg, the fill zone ending at {} deg)",
                m.release_deg, m.fill_zone_deg[1]
            ),
        );
    }
    c.non_negative("meter.strike_off_rise", m.strike_off_rise);
    if m.strike_off_rise.is_finite() && m.strike_off_rise > MAX_RIG_LENGTH {
        c.fail(
            "meter.strike_off_rise",
            m.strike_off_rise,
            &format!("must be at most {MAX_RIG_LENGTH}"),
        );
    }
    let angle = m.strike_off_angle_deg;
    if !(angle.is_finite() && (10.0..=80.0).contains(&angle)) {
        c.fail(
            "meter.strike_off_angle_deg",
            angle,
            "must be within 10-80 deg of the rim's direction of travel",
        );
    }
    let [a, b] = m.fill_zone_deg;
    if !(a.is_finite() && b.is_finite() && -80.0 < a && a < b && b < 40.0) {
        c.fail(
            "meter.fill_zone_deg",
            format!("{:?}", m.fill_zone_deg),
            "must be [upstream, downstream] with -80 < upstream < downstream < 40: the hopper's throat stands on the top of the wheel",
        );
    } else if !(m.release_deg.is_finite() && m.release_deg > b && m.release_deg < a + 360.0) {
        c.fail(
            "meter.release_deg",
            m.release_deg,
            &format!(
                "must lie after the fill zone's end ({b} deg) and before its start one turn on ({} deg)",
                a + 360.0
            ),
        );
    }
    if a.is_finite()
        && b.is_finite()
        && -80.0 < a
        && a < b
        && b < 40.0
        && (10.0..=80.0).contains(&m.strike_off_angle_deg)
        && m.strike_off_angle_deg - b < 10.0
    {
        c.fail(
            "meter.strike_off_angle_deg",
            m.strike_off_angle_deg,
            &format!(
                "must be at least 10 deg above the fill zone's end ({b} deg): the rim there runs {b} deg below the horizontal, and the strike-off ramp must rise at least 10 deg from it"
            ),
        );
    }
    // The belt: below the wheel, above the floor (z = 0).
    if let Some(k) = s.geometry.meshes.iter().position(|x| x.name == m.wheel)
        && let Some(MotionSpec::Rotate { center, .. }) = &s.geometry.meshes[k].motion
        && m.belt_height.is_finite()
        && r.is_finite()
    {
        let bottom = center[2] - r - m.guard_clearance;
        if m.belt_height >= bottom {
            c.fail(
                "meter.belt_height",
                m.belt_height,
                &format!(
                    "must be below the wheel's bottom ({bottom:.4} m: centre z {} m - radius - clearance)",
                    center[2]
                ),
            );
        }
    }
}
