//! The seed meter of `[meter]` as a scene: its geometry (generated STL: the cell wheel and
//! the housing), the world the seeds are poured into, and where its cells are.
//!
//! The geometry, in the wheel's frame (axis a, up u against gravity, s = a x u, so that a
//! point at angle psi from the top is centre + rho (cos psi u + sin psi s) and psi grows
//! in the wheel's sense of rotation):
//!
//! - **wheel** (turning): the rim, a cylinder of `wheel_radius` R and `wheel_width` W,
//!   with `cells` rectangular pockets (`cell_length` along the rim, `cell_width` across it,
//!   `cell_depth` below the rim at their middle, flat floors, end walls parallel to the
//!   cell's middle radius). Only the rim is meshed: the housing's side plates are the
//!   wheel's faces.
//! - **housing** (fixed): the guard, a cylinder of R + `guard_clearance` from the fill
//!   zone's end to the release point (it keeps the seeds in their cells; with
//!   `strike_off_clearance` wider, it narrows to that over `guard_lead_in_deg`); the throat's two
//!   vertical walls, standing on the rim (clearance below them) at the fill zone's ends,
//!   `hopper_throat_height` above the rim's top; the hopper, flaring from the throat to a
//!   top `hopper_top_width` wide across and `hopper_flare` longer at each end,
//!   `hopper_height` above the throat; and the two side plates (x = +/- W/2 in the wheel's
//!   frame) that close the throat, the rim and the guard at the sides.
//!
//! Both are written by `gpudem meter-geometry` (in mm) and read as `[[geometry.meshes]]`.

use super::factory::{Factory, Region};
use super::rig::{SeedModel, TemplateFit};
use crate::config::{Config, Meter, MotionSpec, ShapeMatch};
use crate::state::World;
use glam::DVec3;

/// Largest angle one facet of a curved surface spans, rad (3 deg: the chord of a 30 mm
/// radius departs from the arc by 0.01 mm, under a thousandth of a seed).
const MAX_FACET: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// The strike-off ramp at the foot of the throat's downstream wall, as (up, side)
/// coordinates of its foot (at the fill zone's end, `meter.strike_off_clearance` over the
/// rim: the guard's clearance unless given) and of its top
/// (`meter.strike_off_rise` higher, or half the way to the throat's top), m. It rises at
/// `meter.strike_off_angle_deg` (45 deg unless given) to the rim's direction of travel
/// there, so that a seed a cell's trailing wall pushes into it slides up and back into the
/// hopper (pushed along the rim, a seed climbs a face at angle a with friction mu while
/// a + atan(mu) < 90 deg: 45 + 29 for the seed on aluminium), instead of being wedged
/// against the cell: a vertical wall there (a = 70 deg at a 20 deg fill-zone end) jammed
/// seeds standing proud of their cells until they shot out (measured: runs ended at
/// 50 m/s).
pub fn ramp(m: &Meter) -> [f64; 4] {
    let rg = m.wheel_radius + m.strike_off_gap();
    let a = m.fill_zone_deg[1].to_radians();
    let (u0, s0) = (rg * a.cos(), rg * a.sin());
    // The rim's travel there, (-sin a, cos a) in (up, side), turned by the ramp's angle
    // outwards (towards the radial direction (cos a, sin a)).
    let b = m.strike_off_angle_deg.to_radians();
    let (du, ds) = (
        -a.sin() * b.cos() + a.cos() * b.sin(),
        a.cos() * b.cos() + a.sin() * b.sin(),
    );
    let top = m.wheel_radius + m.hopper_throat_height;
    let rise = m.strike_off_rise.min(0.5 * (top - u0)).max(0.0);
    let run = if du > 1e-9 { rise / du } else { 0.0 };
    [u0, s0, u0 + run * du, s0 + run * ds]
}

/// The wheel's frame: centre, axis, up and side (unit vectors, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelFrame {
    /// A point of the axis (the wheel's middle), m.
    pub center: DVec3,
    /// Unit axis (right-handed sense of rotation).
    pub axis: DVec3,
    /// Unit up: against gravity, square to the axis (angle 0).
    pub up: DVec3,
    /// axis x up (angle 90 deg).
    pub side: DVec3,
}

impl WheelFrame {
    /// The frame of `cfg`'s wheel (its mesh's rotation and gravity); the config is
    /// validated, so the wheel exists and turns about a horizontal axis.
    pub fn of(cfg: &Config) -> Result<WheelFrame, String> {
        let s = cfg.scene();
        let m = meter_of(cfg)?;
        let spec = &s.geometry.meshes[wheel_index(cfg)?];
        let Some(MotionSpec::Rotate { axis, center, .. }) = &spec.motion else {
            return Err(format!(
                "meter.wheel {:?}: its mesh does not rotate",
                m.wheel
            ));
        };
        let axis = DVec3::from_array(*axis).normalize();
        let up = -DVec3::from_array(s.simulation.gravity).normalize();
        let up = (up - axis * axis.dot(up)).normalize();
        Ok(WheelFrame {
            center: DVec3::from_array(*center),
            axis,
            up,
            side: axis.cross(up),
        })
    }

    /// The point at angle `psi` (rad, from the top in the sense of rotation), distance
    /// `rho` from the axis (m) and `x` along it from the middle (m).
    pub fn point(&self, psi: f64, rho: f64, x: f64) -> DVec3 {
        self.center + self.axis * x + (self.up * psi.cos() + self.side * psi.sin()) * rho
    }

    /// A point's (angle in (-pi, pi], distance from the axis, position along it).
    pub fn polar(&self, p: DVec3) -> (f64, f64, f64) {
        let d = p - self.center;
        let (u, s) = (d.dot(self.up), d.dot(self.side));
        (s.atan2(u), u.hypot(s), d.dot(self.axis))
    }
}

/// The `[meter]` of a config, or why it has none.
pub fn meter_of(cfg: &Config) -> Result<&Meter, String> {
    cfg.scene()
        .meter
        .as_ref()
        .ok_or_else(|| format!("{}: no [meter] section: not a seed-meter scene", cfg.source))
}

/// Which of `geometry.meshes` is the meter's wheel.
fn wheel_index(cfg: &Config) -> Result<usize, String> {
    let m = meter_of(cfg)?;
    cfg.scene()
        .geometry
        .meshes
        .iter()
        .position(|x| x.name == m.wheel)
        .ok_or_else(|| format!("meter.wheel {:?}: no such mesh", m.wheel))
}

/// A triangle of the generated geometry, m.
type Tri = [DVec3; 3];

fn quad(out: &mut Vec<Tri>, a: DVec3, b: DVec3, c: DVec3, d: DVec3) {
    out.push([a, b, c]);
    out.push([a, c, d]);
}

/// Facets of an arc from `a` to `b` rad: at least `min`, none wider than [`MAX_FACET`].
fn arc_steps(a: f64, b: f64, min: usize) -> Vec<f64> {
    let n = (((b - a) / MAX_FACET).ceil() as usize).max(min);
    (0..=n).map(|k| a + (b - a) * k as f64 / n as f64).collect()
}

/// Where cell `k`'s middle is before the wheel turns, rad.
pub fn cell_angle(m: &Meter, k: u32) -> f64 {
    m.first_cell_deg.to_radians() + std::f64::consts::TAU * f64::from(k) / f64::from(m.cells)
}

/// The wheel's rim with its cells, in its rest pose, m.
pub fn wheel_triangles(m: &Meter, f: &WheelFrame) -> Vec<Tri> {
    let (r, hw, hc) = (m.wheel_radius, 0.5 * m.wheel_width, 0.5 * m.cell_width);
    let beta = m.cell_half_angle();
    // Where the opening starts behind the cell's middle (beyond its chamfer).
    let back = if m.cell_chamfer > 0.0 {
        m.cell_trailing_angle()
    } else {
        beta
    };
    let mut out = Vec::new();
    let bands = [(-hw, -hc), (-hc, hc), (hc, hw)];
    for k in 0..m.cells {
        let c = cell_angle(m, k);
        let next = cell_angle(m, k + 1);
        // The opening: the rim's side strips only, then the pocket.
        let opening = arc_steps(c - back, c + beta, 2);
        for w in opening.windows(2) {
            for (xa, xb) in [bands[0], bands[2]] {
                quad(
                    &mut out,
                    f.point(w[0], r, xa),
                    f.point(w[1], r, xa),
                    f.point(w[1], r, xb),
                    f.point(w[0], r, xb),
                );
            }
        }
        // The rim between this cell and the next: all three strips.
        for w in arc_steps(c + beta, next - back, 1).windows(2) {
            for (xa, xb) in bands {
                quad(
                    &mut out,
                    f.point(w[0], r, xa),
                    f.point(w[1], r, xa),
                    f.point(w[1], r, xb),
                    f.point(w[0], r, xb),
                );
            }
        }
        // The pocket: floor at r - depth along the cell's middle radius, end walls
        // parallel to it, side walls closed by the rim's arc.
        let (mid, tangent) = (
            f.up * c.cos() + f.side * c.sin(),
            -f.up * c.sin() + f.side * c.cos(),
        );
        let floor =
            |tau: f64, x: f64| f.center + f.axis * x + mid * (r - m.cell_depth) + tangent * tau;
        let hl = 0.5 * m.cell_length;
        quad(
            &mut out,
            floor(-hl, -hc),
            floor(hl, -hc),
            floor(hl, hc),
            floor(-hl, hc),
        );
        // The trailing wall's top: on the rim, or where the chamfer cuts it.
        let wall_top = |x: f64| {
            if m.cell_chamfer > 0.0 {
                f.center + f.axis * x + mid * (r * beta.cos() - m.cell_chamfer) + tangent * (-hl)
            } else {
                f.point(c - beta, r, x)
            }
        };
        quad(
            &mut out,
            floor(-hl, -hc),
            floor(-hl, hc),
            wall_top(hc),
            wall_top(-hc),
        );
        quad(
            &mut out,
            floor(hl, -hc),
            floor(hl, hc),
            f.point(c + beta, r, hc),
            f.point(c + beta, r, -hc),
        );
        if m.cell_chamfer > 0.0 {
            quad(
                &mut out,
                wall_top(-hc),
                wall_top(hc),
                f.point(c - back, r, hc),
                f.point(c - back, r, -hc),
            );
        }
        for x in [-hc, hc] {
            // Convex: floor's two ends, then the arc from the leading end back (and the
            // chamfer's foot on the trailing wall).
            let f0 = floor(-hl, x);
            let mut ring = vec![floor(hl, x)];
            ring.extend(opening.iter().rev().map(|psi| f.point(*psi, r, x)));
            if m.cell_chamfer > 0.0 {
                ring.push(wall_top(x));
            }
            for w in ring.windows(2) {
                out.push([f0, w[0], w[1]]);
            }
        }
    }
    out
}

/// The housing (guard, throat, hopper, side plates), m.
pub fn housing_triangles(m: &Meter, f: &WheelFrame) -> Vec<Tri> {
    let hw = 0.5 * m.wheel_width;
    let rg = m.wheel_radius + m.guard_clearance;
    let a_in = m.fill_zone_deg[0].to_radians();
    let a_out = m.fill_zone_deg[1].to_radians();
    let release = m.release_deg.to_radians();
    // A point by its (up, side, axis) coordinates relative to the centre.
    let at = |u: f64, s: f64, x: f64| f.center + f.up * u + f.side * s + f.axis * x;
    let mut out = Vec::new();
    // Guard: from the strike-off's gap narrowing to its own over the lead-in, if any.
    let lead = m.guard_lead_in_deg.to_radians();
    let rs = m.wheel_radius + m.strike_off_gap();
    let mut guard: Vec<(f64, f64)> = Vec::new();
    if lead > 0.0 {
        for psi in arc_steps(a_out, a_out + lead, 1) {
            guard.push((psi, rs + (rg - rs) * (psi - a_out) / lead));
        }
        guard.pop();
        guard.extend(
            arc_steps(a_out + lead, release, 1)
                .into_iter()
                .map(|p| (p, rg)),
        );
    } else {
        guard.extend(arc_steps(a_out, release, 1).into_iter().map(|p| (p, rg)));
    }
    for w in guard.windows(2) {
        let ((p0, r0), (p1, r1)) = (w[0], w[1]);
        quad(
            &mut out,
            f.point(p0, r0, -hw),
            f.point(p1, r1, -hw),
            f.point(p1, r1, hw),
            f.point(p0, r0, hw),
        );
    }
    // Throat walls, from just over the rim to the hopper's bottom. The upstream one is
    // vertical (the rim runs away from it). The downstream one strikes off: its foot is a
    // ramp (see [`ramp`]), then it is vertical.
    let top = m.wheel_radius + m.hopper_throat_height;
    let s_in = rg * a_in.sin();
    let u_in = rg * a_in.cos();
    quad(
        &mut out,
        at(u_in, s_in, -hw),
        at(u_in, s_in, hw),
        at(top, s_in, hw),
        at(top, s_in, -hw),
    );
    let [u0, s0, u1, s_out] = ramp(m);
    quad(
        &mut out,
        at(u0, s0, -hw),
        at(u0, s0, hw),
        at(u1, s_out, hw),
        at(u1, s_out, -hw),
    );
    quad(
        &mut out,
        at(u1, s_out, -hw),
        at(u1, s_out, hw),
        at(top, s_out, hw),
        at(top, s_out, -hw),
    );
    // Hopper: four trapezoids from the throat's top to the hopper's.
    let (ht, hx, fl) = (
        top + m.hopper_height,
        0.5 * m.hopper_top_width,
        m.hopper_flare,
    );
    let b = [
        at(top, s_in, -hw),
        at(top, s_out, -hw),
        at(top, s_out, hw),
        at(top, s_in, hw),
    ];
    let t = [
        at(ht, s_in - fl, -hx),
        at(ht, s_out + fl, -hx),
        at(ht, s_out + fl, hx),
        at(ht, s_in - fl, hx),
    ];
    for k in 0..4 {
        let j = (k + 1) % 4;
        quad(&mut out, b[k], b[j], t[j], t[k]);
    }
    // Side plates: they close the throat, the rim and the guard at the wheel's faces.
    let reach = rg.max(rs) + 0.005;
    for x in [-hw, hw] {
        quad(
            &mut out,
            at(-reach, -reach, x),
            at(-reach, reach, x),
            at(top, reach, x),
            at(top, -reach, x),
        );
    }
    out
}

/// Triangles in m as an STL's, in mm.
pub fn to_mm(tris: &[Tri]) -> Vec<[[f32; 3]; 3]> {
    tris.iter()
        .map(|t| t.map(|v| (v * 1000.0).as_vec3().to_array()))
        .collect()
}

/// The hopper's fill region: the box inscribed in its flared part's upper 40 %, in world
/// coordinates (the factory keeps each seed's bounding radius inside it).
pub fn fill_region(m: &Meter, f: &WheelFrame) -> Region {
    let rg = m.wheel_radius + m.guard_clearance;
    let a_in = m.fill_zone_deg[0].to_radians();
    let top = m.wheel_radius + m.hopper_throat_height;
    let frac = 0.6;
    let low = top + frac * m.hopper_height;
    let hx = 0.5 * m.wheel_width + frac * (0.5 * m.hopper_top_width - 0.5 * m.wheel_width);
    let (s0, s1) = (
        rg * a_in.sin() - frac * m.hopper_flare,
        ramp(m)[3] + frac * m.hopper_flare,
    );
    let corners = [(low, s0, -hx), (top + m.hopper_height, s1, hx)];
    let p = |(u, s, x): (f64, f64, f64)| f.center + f.up * u + f.side * s + f.axis * x;
    let (a, b) = (p(corners[0]), p(corners[1]));
    Region::Box {
        lo: a.min(b).as_vec3(),
        hi: a.max(b).as_vec3(),
    }
}

/// A built seed meter.
pub struct MeterRig {
    /// The world: floor, the scene's meshes (the wheel among them).
    pub world: World,
    /// The hopper's fill.
    pub factory: Factory,
    /// Which of `world.meshes` is the wheel.
    pub wheel: usize,
    /// The wheel's frame.
    pub frame: WheelFrame,
    /// Linear scale on every template.
    pub size_scale: f64,
    /// Which rule fixed the templates' size.
    pub shape_match: ShapeMatch,
    /// The mean seed's template against the shape and the measured seed.
    pub template: TemplateFit,
    /// Largest sphere radius any seed can have, m.
    pub max_sphere_radius: f32,
}

/// Build the meter of `cfg` with `seed` for every random choice. The wheel mesh's reach
/// from its axis must be `meter.wheel_radius` (within 1 %): the cells are counted where
/// `[meter]` says they are.
pub fn build(cfg: &Config, seed: u64) -> Result<MeterRig, String> {
    let s = cfg.scene();
    let m = meter_of(cfg)?;
    let frame = WheelFrame::of(cfg)?;
    let mut model = SeedModel::of(cfg)?;
    let mut world = model.take_world();
    world.meshes = super::rig::mesh_walls(cfg, 2.0 * model.max_sphere_radius)?;
    let wheel = wheel_index(cfg)?;
    let reach = world.meshes[wheel]
        .posed_vertices(0.0)
        .iter()
        .map(|v| frame.polar(v.as_dvec3()).1)
        .fold(0.0f64, f64::max);
    if (reach - m.wheel_radius).abs() > 0.01 * m.wheel_radius {
        return Err(format!(
            "geometry.meshes[{wheel}] ({}): the wheel reaches {:.5} m from its axis, meter.wheel_radius is {} m: the mesh is not this meter's wheel (units? regenerate it with `gpudem meter-geometry`)",
            m.wheel, reach, m.wheel_radius
        ));
    }
    let region = fill_region(m, &frame);
    let factory = model.factory(region, m.factory.rate, m.factory.count, seed);
    Ok(MeterRig {
        world,
        factory,
        wheel,
        frame,
        size_scale: model.size_scale,
        shape_match: s.effects.shape.match_,
        template: model.template,
        max_sphere_radius: model.max_sphere_radius,
    })
}

impl MeterRig {
    /// Move the world out (for an engine to step), leaving an empty one in its place.
    pub fn take_world(&mut self) -> World {
        self.world.take()
    }
}

/// Which cell holds a seed whose centre of mass is at `p` (m) with the wheel turned by
/// `turned` rad: the cell whose pocket's footprint holds the centre (within half its
/// length along the rim and half its width across), with the centre between the pocket's
/// floor and the guard's reach (`reach` m beyond the rim).
pub fn cell_holding(m: &Meter, f: &WheelFrame, p: DVec3, turned: f64, reach: f64) -> Option<u32> {
    let (psi, rho, x) = f.polar(p);
    if x.abs() > 0.5 * m.cell_width || rho > m.wheel_radius + reach {
        return None;
    }
    let (k, off) = nearest_cell(m, psi, turned);
    // Along the rim at the centre's distance: the pocket's walls are parallel, so the
    // offset across the cell's middle radius is rho sin(off).
    let (along, radial) = (rho * off.sin(), rho * off.cos());
    (along.abs() <= 0.5 * m.cell_length && radial >= m.wheel_radius - m.cell_depth).then_some(k)
}

/// The cell nearest the angle `psi` (rad from the top) with the wheel turned by `turned`
/// rad, and `psi`'s angle from that cell's middle, rad (in (-pi, pi], positive ahead of it
/// in the sense of rotation).
pub fn nearest_cell(m: &Meter, psi: f64, turned: f64) -> (u32, f64) {
    let pitch = std::f64::consts::TAU / f64::from(m.cells);
    // The angle in the wheel's rest frame, from cell 0.
    let rel = (psi - turned - m.first_cell_deg.to_radians()).rem_euclid(std::f64::consts::TAU);
    let k = ((rel / pitch).round() as u32) % m.cells;
    let off = rel - f64::from(k) * pitch;
    let off = if off > std::f64::consts::PI {
        off - std::f64::consts::TAU
    } else {
        off
    };
    (k, off)
}

/// Turning a point `p` (m) of the wheel by its motion at time `t` needs the wheel's angle;
/// this is it for a [`crate::state::MeshMotion::Rotate`] (0 for any other motion), rad.
pub fn turned(world: &World, wheel: usize, t: f64) -> f64 {
    match world.meshes[wheel].motion {
        crate::state::MeshMotion::Rotate {
            omega, start, stop, ..
        } => f64::from(omega) * (t.min(stop) - start).max(0.0),
        _ => 0.0,
    }
}

/// The cell-wheel's and housing's STL bytes (binary, mm) for `cfg`'s meter.
pub fn geometry_files(cfg: &Config) -> Result<(Vec<u8>, Vec<u8>), String> {
    let m = meter_of(cfg)?;
    let f = WheelFrame::of(cfg)?;
    Ok((
        super::stl::write(&to_mm(&wheel_triangles(m, &f)), true),
        super::stl::write(&to_mm(&housing_triangles(m, &f)), true),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meter() -> Meter {
        Meter {
            wheel: "wheel".into(),
            housing: "housing".into(),
            wheel_radius: 0.03,
            wheel_width: 0.012,
            cells: 12,
            cell_length: 0.0075,
            cell_width: 0.006,
            cell_depth: 0.0045,
            first_cell_deg: 0.0,
            cell_chamfer: 0.0,
            fill_zone_deg: [-35.0, 20.0],
            release_deg: 180.0,
            guard_clearance: 0.001,
            hopper_throat_height: 0.008,
            hopper_height: 0.04,
            hopper_top_width: 0.04,
            hopper_flare: 0.01,
            strike_off_clearance: None,
            guard_lead_in_deg: 0.0,
            strike_off_rise: crate::config::DEFAULT_STRIKE_OFF_RISE,
            strike_off_angle_deg: crate::config::DEFAULT_STRIKE_OFF_ANGLE_DEG,
            factory: crate::config::MeterFactory {
                count: 10,
                rate: 100.0,
            },
            settle_time: 0.1,
            crush_force: 2.0,
            cells_counted: 4,
            forward_speed: 0.5,
            belt_height: 0.02,
        }
    }

    /// The strike-off ramp rises from the guard's radius at the fill zone's end, at its
    /// angle to the rim's direction of travel there, by its rise (or half the way to the
    /// throat's top): checked against the closed form for three angles and two rises.
    #[test]
    fn the_strike_off_ramp_has_its_angle_and_rise() {
        for (angle, rise, fill_end) in [
            (45.0, 0.004, 20.0),
            (30.0, 0.004, 20.0),
            (20.0, 0.002, -10.0),
            (45.0, 0.1, 20.0),
        ] {
            let mut m = meter();
            m.strike_off_angle_deg = angle;
            m.strike_off_rise = rise;
            m.fill_zone_deg[1] = fill_end;
            let [u0, s0, u1, s1] = ramp(&m);
            let a = f64::to_radians(fill_end);
            let rg = m.wheel_radius + m.guard_clearance;
            assert!((u0 - rg * a.cos()).abs() < 1e-12 && (s0 - rg * a.sin()).abs() < 1e-12);
            let top = m.wheel_radius + m.hopper_throat_height;
            let want_rise = rise.min(0.5 * (top - u0));
            assert!(
                (u1 - u0 - want_rise).abs() < 1e-12,
                "{angle}: rise {}",
                u1 - u0
            );
            // Its angle to the travel (-sin a, cos a) in (up, side).
            let (du, ds) = (u1 - u0, s1 - s0);
            let along = -a.sin() * du + a.cos() * ds;
            let outward = a.cos() * du + a.sin() * ds;
            let got = outward.atan2(along).to_degrees();
            assert!((got - angle).abs() < 1e-9, "{angle}: got {got}");
        }
    }

    /// A chamfered trailing edge: the wall's top `cell_chamfer` below the rim, a face at
    /// 45 deg in the cell's frame from it back to the rim, the rest of the wheel as before
    /// (no degenerate facet, the rim's reach, the floor's corners).
    #[test]
    fn a_chamfered_cell_has_its_45_degree_face_on_the_trailing_edge() {
        let (mut m, f) = (meter(), frame());
        m.cell_chamfer = 0.001;
        let w = wheel_triangles(&m, &f);
        let c = cell_angle(&m, 0);
        let (mid, tangent) = (
            f.up * c.cos() + f.side * c.sin(),
            -f.up * c.sin() + f.side * c.cos(),
        );
        let mut chamfer = Vec::new();
        for t in &w {
            let area = (t[1] - t[0]).cross(t[2] - t[0]).length();
            assert!(area > 1e-12, "degenerate triangle {t:?}");
            let n = (t[1] - t[0]).cross(t[2] - t[0]).normalize();
            let centre = (t[0] + t[1] + t[2]) / 3.0 - f.center;
            let near_cell0 = centre.dot(tangent).abs() < 0.01 && centre.dot(mid) > 0.0;
            let half = std::f64::consts::FRAC_1_SQRT_2;
            if near_cell0
                && (n.dot(mid).abs() - half).abs() < 1e-9
                && (n.dot(tangent).abs() - half).abs() < 1e-9
            {
                chamfer.push(*t);
            }
        }
        assert_eq!(chamfer.len(), 2, "one quad at 45 deg on cell 0");
        let hl = 0.5 * m.cell_length;
        let top = m.wheel_radius * m.cell_half_angle().cos() - m.cell_chamfer;
        for v in chamfer.iter().flatten() {
            let (t, h) = ((*v - f.center).dot(tangent), (*v - f.center).dot(mid));
            // On the trailing wall's cut top, or on the rim behind it.
            let on_wall = (t + hl).abs() < 1e-12 && (h - top).abs() < 1e-12;
            let on_rim = ((t * t + h * h).sqrt() - m.wheel_radius).abs() < 1e-12 && t < -hl;
            assert!(on_wall || on_rim, "({t}, {h})");
        }
        let reach = w
            .iter()
            .flatten()
            .map(|v| f.polar(*v).1)
            .fold(0.0f64, f64::max);
        assert!((reach - m.wheel_radius).abs() < 1e-12);
    }

    /// A strike-off wider than the guard: the ramp's foot at its gap, the guard narrowing
    /// linearly to its own clearance over the lead-in, and its own clearance after.
    #[test]
    fn the_guard_narrows_from_the_strike_offs_gap_over_its_lead_in() {
        let (mut m, f) = (meter(), frame());
        m.strike_off_clearance = Some(0.002);
        m.guard_lead_in_deg = 10.0;
        let rs = m.wheel_radius + 0.002;
        let rg = m.wheel_radius + m.guard_clearance;
        let [u0, s0, _, _] = ramp(&m);
        assert!(
            (u0.hypot(s0) - rs).abs() < 1e-12,
            "the ramp's foot at the gap"
        );
        let (a, lead) = (m.fill_zone_deg[1], m.guard_lead_in_deg);
        let mut seen = (false, false);
        for t in housing_triangles(&m, &f) {
            for v in t {
                let (psi, rho, _) = f.polar(v);
                let deg = psi.to_degrees();
                if rho > m.wheel_radius + 0.003 || !(a - 1e-9..=179.0).contains(&deg) {
                    continue; // not the guard
                }
                let want = if deg < a + lead {
                    seen.0 = true;
                    rs + (rg - rs) * (deg - a) / lead
                } else {
                    seen.1 = true;
                    rg
                };
                assert!(
                    (rho - want).abs() < 1e-9,
                    "at {deg} deg: {rho} against {want}"
                );
            }
        }
        assert!(seen.0 && seen.1, "vertices on the lead-in and after it");
    }

    fn frame() -> WheelFrame {
        WheelFrame {
            center: DVec3::new(0.0, 0.0, 0.08),
            axis: DVec3::X,
            up: DVec3::Z,
            side: DVec3::X.cross(DVec3::Z),
        }
    }

    /// A point in the middle of cell k's pocket is held by cell k (and by no cell once
    /// the wheel has turned half a pitch); one over the rim between cells by none.
    #[test]
    fn a_seed_in_a_pocket_is_in_that_cell_only() {
        let (m, f) = (meter(), frame());
        let pitch = std::f64::consts::TAU / 12.0;
        for k in 0..12 {
            for turned in [0.0, 0.3, 2.0, -1.0, 7.0] {
                let psi = cell_angle(&m, k) + turned;
                let p = f.point(psi, m.wheel_radius - 0.5 * m.cell_depth, 0.001);
                assert_eq!(
                    cell_holding(&m, &f, p, turned, 0.004),
                    Some(k),
                    "{k} {turned}"
                );
                assert_eq!(cell_holding(&m, &f, p, turned + 0.5 * pitch, 0.004), None);
                // Off to the side of the pocket, over the rim's strip.
                let q = f.point(psi, m.wheel_radius + 0.001, 0.0045);
                assert_eq!(cell_holding(&m, &f, q, turned, 0.004), None);
                // Above the guard's reach.
                let q = f.point(psi, m.wheel_radius + 0.005, 0.0);
                assert_eq!(cell_holding(&m, &f, q, turned, 0.004), None);
            }
        }
    }

    /// The generated wheel: every vertex within the rim's radius, the pockets' floors at
    /// the cell depth, the width as asked; the housing's guard at its clearance.
    #[test]
    fn the_generated_wheel_has_the_meters_dimensions() {
        let (m, f) = (meter(), frame());
        let w = wheel_triangles(&m, &f);
        let mut reach = (f64::INFINITY, 0.0f64);
        for t in &w {
            for v in t {
                let (_, rho, x) = f.polar(*v);
                reach = (reach.0.min(rho), reach.1.max(rho));
                assert!(x.abs() <= 0.5 * m.wheel_width + 1e-12);
            }
            let area = (t[1] - t[0]).cross(t[2] - t[0]).length();
            assert!(area > 1e-12, "degenerate triangle {t:?}");
        }
        assert!((reach.1 - m.wheel_radius).abs() < 1e-12, "{reach:?}");
        // The floor's corners are the pocket's nearest points to the axis.
        let hl = 0.5 * m.cell_length;
        let corner = ((m.wheel_radius - m.cell_depth).powi(2) + hl * hl).sqrt();
        assert!((reach.0 - corner).abs() < 1e-12, "{reach:?} {corner}");
        let h = housing_triangles(&m, &f);
        let guard: Vec<f64> = h
            .iter()
            .flat_map(|t| t.iter())
            .map(|v| f.polar(*v))
            .filter(|(psi, _, _)| psi.abs() > 1.0) // past the throat, on the guard
            .map(|(_, rho, _)| rho)
            .filter(|rho| *rho < m.wheel_radius + 0.003)
            .collect();
        assert!(!guard.is_empty());
        for rho in guard {
            assert!(
                (rho - m.wheel_radius - m.guard_clearance).abs() < 1e-12,
                "{rho}"
            );
        }
    }
}
