//! CPU mirror of the stage `dem_forces` (shaders/dem_forces.wgsl): for each sphere of one
//! world, the force and torque of its pair and wall contacts (about its clump's centre),
//! its new tangential springs and wall-face springs, from the state the stage reads: the
//! spheres as placed, the clumps' kinematics, the neighbour lists, the last step's springs.
//!
//! The same rules as the shader, line for line: a listed partner counts when the spheres
//! overlap (exact length test); the pair is evaluated in canonical order (body 1 = the
//! smaller sphere id), the larger id taking the opposite force and rolling torque; sums
//! run in list order, then over walls and their faces; a spring takes a slot only when it
//! is non-zero. The law is `physics::contact::hertz_mindlin`, the CPU reference's own.
//! Arithmetic is f32 like the GPU; the stage-alone test compares within f32 rounding.

use crate::physics::contact::{ContactHistory, ContactInput, hertz_mindlin};
use crate::state::{World, wall_contacts};
use glam::Vec3;

/// One clump as `dem_forces` reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceClump {
    /// Centre of mass, m.
    pub pos: Vec3,
    /// Mass, kg.
    pub mass: f32,
    /// Velocity of the centre of mass, m/s.
    pub vel: Vec3,
    /// Angular velocity in the world frame, rad/s.
    pub w_world: Vec3,
}

/// What `dem_forces` reads besides the world's fixed data.
#[derive(Clone, Copy)]
pub struct ForcesIn<'a> {
    /// Walls, time step, material pairs and law options of the world.
    pub world: &'a World,
    /// Time at which the walls are placed, s (the world's time at the start of the step).
    pub t: f32,
    /// Per sphere: centre (m), radius (m), clump (world-local).
    pub spheres: &'a [(Vec3, f32, u32)],
    /// Per clump (world-local).
    pub clumps: &'a [ForceClump],
    /// Per sphere: its neighbour list (world-local partner ids, in the stage's order).
    pub lists: &'a [Vec<u32>],
    /// Per sphere: the last step's springs (partner, history).
    pub springs: &'a [Vec<(u32, ContactHistory)>],
    /// Per sphere: the last step's wall-face springs by history slot (zero: none).
    pub wall_springs: &'a [Vec<ContactHistory>],
}

/// What `dem_forces` writes for one sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct SphereLoad {
    /// Force from its contacts, N (world frame; gravity is added per clump later).
    pub force: Vec3,
    /// Torque of those contacts about its clump's centre, N m.
    pub torque: Vec3,
    /// Its new non-zero springs (partner, history), in evaluation order.
    pub springs: Vec<(u32, ContactHistory)>,
    /// Its new wall-face springs by slot (zero where there is no contact).
    pub wall_springs: Vec<ContactHistory>,
    /// Sum of the contact force magnitudes, N: the scale of `force`'s rounding error.
    pub force_scale: f32,
    /// Sum of |lever| |force| + |rolling torque| over the contacts, N m: the scale of
    /// `torque`'s rounding error.
    pub torque_scale: f32,
    /// The force's change if every overlap moved by one f32 ulp of the length it is taken
    /// from (sum over contacts of 1.5 |F| ulp / overlap, N: the Hertz force goes as
    /// overlap^1.5). An overlap is the difference of two nearly equal f32 lengths (r_a +
    /// r_b and the centre distance; a wall's distance from a sphere centre), and the
    /// shader's `length` and `dot` need not round as Rust's do, so the stage may differ
    /// from the mirror by this much on contacts that have only just begun.
    pub force_rounding: f32,
    /// The same for the torque (each contact's term times its lever), N m.
    pub torque_rounding: f32,
    /// The largest relative change of a contact's law from one such ulp, 1.5 ulp /
    /// overlap (dimensionless): the springs of sliding contacts scale with the normal
    /// force, so they carry it too.
    pub overlap_rounding: f32,
    /// Pair contacts (overlapping partners).
    pub pairs: u32,
    /// Wall-face contacts.
    pub walls: u32,
}

/// Mirror of `dem_forces` for one world.
pub fn dem_forces(inp: &ForcesIn<'_>) -> Vec<SphereLoad> {
    let w = inp.world;
    let slots: usize = w.walls.iter().map(|wall| wall.faces()).sum();
    let mut hits = Vec::new();
    (0..inp.spheres.len())
        .map(|i| {
            let (pi, ri, ci) = inp.spheres[i];
            let c_i = inp.clumps[ci as usize];
            let mut out = SphereLoad {
                force: Vec3::ZERO,
                torque: Vec3::ZERO,
                springs: Vec::new(),
                wall_springs: vec![ContactHistory::ZERO; slots],
                force_scale: 0.0,
                torque_scale: 0.0,
                force_rounding: 0.0,
                torque_rounding: 0.0,
                overlap_rounding: 0.0,
                pairs: 0,
                walls: 0,
            };
            for &j in &inp.lists[i] {
                let i_is_a = (i as u32) < j;
                let (pj, rj, cj) = inp.spheres[j as usize];
                let c_j = inp.clumps[cj as usize];
                let ((pa, ra), (pb, rb)) = if i_is_a {
                    ((pi, ri), (pj, rj))
                } else {
                    ((pj, rj), (pi, ri))
                };
                let (ca, cb) = if i_is_a { (c_i, c_j) } else { (c_j, c_i) };
                let d = pa - pb;
                let dist = d.length();
                let overlap = ra + rb - dist;
                if overlap <= 0.0 || dist <= 0.0 {
                    continue;
                }
                out.pairs += 1;
                let nrm = d / dist;
                let cp = pa - nrm * (ra - overlap * 0.5);
                let va = ca.vel + ca.w_world.cross(cp - ca.pos);
                let vb = cb.vel + cb.w_world.cross(cp - cb.pos);
                let mut h = inp.springs[i]
                    .iter()
                    .find(|s| s.0 == j)
                    .map_or(ContactHistory::ZERO, |s| s.1);
                let law = hertz_mindlin(
                    &ContactInput {
                        normal: nrm,
                        overlap,
                        r_eff: ra * rb / (ra + rb),
                        m_eff: ca.mass * cb.mass / (ca.mass + cb.mass),
                        v_rel: va - vb,
                        w_rel: ca.w_world - cb.w_world,
                        lever1: (cp - ca.pos).length(),
                        radius1: ra,
                        radius2: rb,
                        dt: w.dt,
                    },
                    &w.seed_seed,
                    &w.options,
                    &mut h,
                );
                if !h.is_zero() {
                    out.springs.push((j, h));
                }
                let lever = cp - c_i.pos;
                let sensitivity = 1.5 * f32::EPSILON * (ra + rb) / overlap;
                let rounding = law.force.length() * sensitivity;
                out.overlap_rounding = out.overlap_rounding.max(sensitivity);
                out.force_rounding += rounding;
                out.torque_rounding += rounding * lever.length();
                out.force_scale += law.force.length();
                out.torque_scale +=
                    lever.length() * law.force.length() + law.rolling_torque.length();
                if i_is_a {
                    out.force += law.force;
                    out.torque += lever.cross(law.force) + law.rolling_torque;
                } else {
                    out.force -= law.force;
                    out.torque += lever.cross(-law.force) - law.rolling_torque;
                }
            }
            let mut slot0 = 0usize;
            for wall in &w.walls {
                hits.clear();
                wall_contacts(wall, pi, ri, inp.t, &mut hits);
                for &(nrm, overlap, cp, wv, face) in &hits {
                    let slot = slot0 + face as usize;
                    out.walls += 1;
                    let vi = c_i.vel + c_i.w_world.cross(cp - c_i.pos);
                    let mut h = inp.wall_springs[i][slot];
                    let law = hertz_mindlin(
                        &ContactInput {
                            normal: nrm,
                            overlap,
                            r_eff: ri,
                            m_eff: c_i.mass,
                            v_rel: vi - wv,
                            w_rel: c_i.w_world,
                            lever1: (cp - c_i.pos).length(),
                            radius1: ri,
                            radius2: f32::INFINITY,
                            dt: w.dt,
                        },
                        &w.seed_wall,
                        &w.options,
                        &mut h,
                    );
                    out.wall_springs[slot] = h;
                    // A wall's distance comes from the coordinates themselves.
                    let ulp = f32::EPSILON * pi.abs().max(cp.abs()).max_element();
                    let sensitivity = 1.5 * ulp / overlap;
                    let rounding = law.force.length() * sensitivity;
                    out.overlap_rounding = out.overlap_rounding.max(sensitivity);
                    out.force_rounding += rounding;
                    out.torque_rounding += rounding * (cp - c_i.pos).length();
                    out.force_scale += law.force.length();
                    out.torque_scale +=
                        (cp - c_i.pos).length() * law.force.length() + law.rolling_torque.length();
                    out.force += law.force;
                    out.torque += (cp - c_i.pos).cross(law.force) + law.rolling_torque;
                }
                slot0 += wall.faces();
            }
            out
        })
        .collect()
}
