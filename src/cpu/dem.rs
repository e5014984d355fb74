//! The CPU reference DEM integrator: rigid multi-sphere clumps, Hertz-Mindlin contacts with
//! tangential history and rolling friction (src/physics/contact.rs), walls, a uniform-grid
//! neighbour search and the time integration.
//!
//! It is the oracle the WGSL pipeline is checked against, and the fallback engine on
//! machines without any adapter: physically right first, simple to read second. Numbers
//! are f32 like the GPU; f64 is used only where noted (time, energy sums for reports).
//!
//! Integration, per step of dt:
//! - translation: semi-implicit Euler, v += F/m dt, x += v dt;
//! - rotation: orientation quaternion q and body-frame angular velocity w_b integrated
//!   together with classical RK4 on q' = q (0, w_b) / 2, I w_b' = t_b - w_b x (I w_b)
//!   (Euler's equations with principal inertia I), the world torque held over the step;
//!   measured on an asymmetric clump (`gpudem validate`, case 6), RK4 keeps torque-free
//!   energy and angular momentum within 2.1e-5 and 1.1e-5 relative over 1e4 steps at
//!   |w| dt = 0.01 rad (f32 rounding dominates; RK4's truncation error is ~(w dt)^5 per step).

use crate::physics::contact::{ContactInput, LawOptions, PairParams, hertz_mindlin};
use crate::scene::template::ClumpTemplate;
use glam::{Quat, Vec3};

/// HashMap for small integer keys (cells, sphere-id pairs): rustc-hash's Fx hash, several
/// times faster than the default SipHash, whose DoS resistance these keys do not need.
pub type IntMap<K, V> = rustc_hash::FxHashMap<K, V>;

/// A wall (aluminium in the paper's rig).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Wall {
    /// Infinite plane through `point` with unit `normal` pointing into the free side.
    Plane {
        /// A point of the plane, m.
        point: Vec3,
        /// Unit normal towards the particles.
        normal: Vec3,
    },
    /// Finite hollow cylinder with a vertical axis: inner radius, wall thickness, height,
    /// both rims; moves with constant `velocity` from its initial bottom height `z0`.
    Cylinder {
        /// Axis position (x, y), m.
        axis: [f32; 2],
        /// Bottom rim height at t = 0, m.
        z0: f32,
        /// Height, m.
        height: f32,
        /// Inner radius, m.
        inner_radius: f32,
        /// Wall thickness, m.
        thickness: f32,
        /// Prescribed velocity, m/s.
        velocity: Vec3,
        /// Time at which the motion starts, s (before it the wall is at rest).
        start_time: f32,
    },
    /// Axis-aligned box seen from inside (six planes, particles inside).
    Box {
        /// Lower corner, m.
        lo: Vec3,
        /// Upper corner, m.
        hi: Vec3,
    },
}

impl Wall {
    /// Faces with their own tangential history: 1 for a plane or cylinder, 6 for a box
    /// (face ids as in [`WallHit`]).
    pub fn faces(&self) -> usize {
        match self {
            Wall::Box { .. } => 6,
            Wall::Plane { .. } | Wall::Cylinder { .. } => 1,
        }
    }
}

/// One sphere-wall contact: (unit normal from wall to sphere, overlap (m), contact point
/// (m), wall velocity (m/s), face id). Face ids: 0 for a plane or cylinder; 2k (lower) and
/// 2k + 1 (upper) along axis k for a box. The history is keyed by face id, so a sphere in
/// a box corner keeps each face's spring whatever else it touches.
pub type WallHit = (Vec3, f32, Vec3, Vec3, u32);

/// Contacts of a sphere (centre `c`, radius `r`) with a wall at time `t`, appended to `out`.
pub fn wall_contacts(w: &Wall, c: Vec3, r: f32, t: f32, out: &mut Vec<WallHit>) {
    match *w {
        Wall::Plane { point, normal } => {
            let d = (c - point).dot(normal);
            if d < r {
                out.push((normal, r - d, c - normal * d, Vec3::ZERO, 0));
            }
        }
        Wall::Box { lo, hi } => {
            for k in 0..3 {
                let mut n = Vec3::ZERO;
                n[k] = 1.0;
                let d = c[k] - lo[k];
                if d < r {
                    let mut p = c;
                    p[k] = lo[k];
                    out.push((n, r - d, p, Vec3::ZERO, 2 * k as u32));
                }
                let d = hi[k] - c[k];
                if d < r {
                    let mut p = c;
                    p[k] = hi[k];
                    out.push((-n, r - d, p, Vec3::ZERO, 2 * k as u32 + 1));
                }
            }
        }
        Wall::Cylinder {
            axis,
            z0,
            height,
            inner_radius,
            thickness,
            velocity,
            start_time,
        } => {
            let moved = velocity * (t - start_time).max(0.0);
            let vel = if t >= start_time {
                velocity
            } else {
                Vec3::ZERO
            };
            let ax = Vec3::new(axis[0], axis[1], 0.0) + Vec3::new(moved.x, moved.y, 0.0);
            let zb = z0 + moved.z;
            let rel = c - ax;
            let rho = (rel.x * rel.x + rel.y * rel.y).sqrt();
            let radial = if rho > 1e-12 {
                Vec3::new(rel.x / rho, rel.y / rho, 0.0)
            } else {
                Vec3::X
            };
            // Closest point of the wall's (rho, z) rectangle to the centre.
            let (r0, r1, za, zt) = (inner_radius, inner_radius + thickness, zb, zb + height);
            let qr = rho.clamp(r0, r1);
            let qz = c.z.clamp(za, zt);
            let (n2, dist) = if qr == rho && qz == c.z {
                // Centre inside the wall: push out through the nearest face.
                let faces = [
                    (rho - r0, Vec3::ZERO - radial),
                    (r1 - rho, radial),
                    (c.z - za, -Vec3::Z),
                    (zt - c.z, Vec3::Z),
                ];
                let (d, n) = faces
                    .iter()
                    .cloned()
                    .fold(
                        (f32::INFINITY, Vec3::Z),
                        |a, b| if b.0 < a.0 { b } else { a },
                    );
                (n, -d)
            } else {
                let dr = rho - qr;
                let dz = c.z - qz;
                let len = (dr * dr + dz * dz).sqrt();
                (radial * (dr / len) + Vec3::Z * (dz / len), len)
            };
            if dist < r {
                let p = c - n2 * dist;
                out.push((n2, r - dist, p, vel, 0));
            }
        }
    }
}

/// One rigid clump.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    /// Centre of mass, m.
    pub pos: Vec3,
    /// Velocity, m/s.
    pub vel: Vec3,
    /// Orientation (body -> world).
    pub q: Quat,
    /// Angular velocity in the body frame, rad/s.
    pub w_body: Vec3,
    /// Index of its template.
    pub template: u32,
    /// Mass, kg.
    pub mass: f32,
    /// Principal inertia, kg m^2.
    pub inertia: Vec3,
    /// First sphere's global index.
    pub first_sphere: u32,
}

impl Body {
    /// Angular velocity in the world frame.
    pub fn w_world(&self) -> Vec3 {
        self.q * self.w_body
    }

    /// Translational kinetic energy, J.
    pub fn translational_kinetic_energy(&self) -> f64 {
        0.5 * f64::from(self.mass) * f64::from(self.vel.length_squared())
    }

    /// Kinetic energy, J (f64 for sums over many bodies).
    pub fn kinetic_energy(&self) -> f64 {
        let w = self.w_body;
        self.translational_kinetic_energy()
            + 0.5
                * f64::from(
                    self.inertia.x * w.x * w.x
                        + self.inertia.y * w.y * w.y
                        + self.inertia.z * w.z * w.z,
                )
    }
}

/// Why a run stopped.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SimError {
    /// A non-finite or exploding state.
    #[error("step {step} (t = {time:.6} s): body {body} {what}; likely cause: {cause}")]
    Unstable {
        /// Step.
        step: u64,
        /// Simulated time, s.
        time: f64,
        /// Body index.
        body: usize,
        /// What was seen.
        what: String,
        /// Likely cause.
        cause: String,
    },
    /// The engine itself failed (a GPU buffer overflowed, the device was lost).
    #[error("{0}")]
    Engine(String),
}

/// Speed above which a seed is taken to have exploded, m/s (free fall from 1 m is 4.4 m/s).
pub const MAX_SPEED: f32 = 50.0;

/// The reference world.
#[derive(Clone)]
pub struct World {
    /// Clump templates.
    pub templates: Vec<ClumpTemplate>,
    /// Bodies.
    pub bodies: Vec<Body>,
    /// Walls.
    pub walls: Vec<Wall>,
    /// Gravity, m/s^2.
    pub gravity: Vec3,
    /// Time step, s.
    pub dt: f32,
    /// Simulated time, s (f64: 1e6 steps of 1e-5 s lose digits in f32).
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Seed-seed pair.
    pub seed_seed: PairParams,
    /// Seed-wall pair.
    pub seed_wall: PairParams,
    /// Law options.
    pub options: LawOptions,
    /// Tangential history per contact, keyed (sphere a, sphere b) with a < b, or
    /// (sphere, WALL_KEY + wall * 8 + face) for walls.
    pub history: IntMap<(u32, u32), Vec3>,
    /// Contacts in the last step.
    pub contacts: usize,
    /// Forces on bodies in the last step (world), N.
    pub forces: Vec<Vec3>,
    /// Torques on bodies in the last step (world), N m.
    pub torques: Vec<Vec3>,
    /// Per body, the sum of its contact forces' magnitudes in the last step, N: the scale
    /// of the rounding in `forces` (parity tolerances are relative to it).
    pub force_scale: Vec<f32>,
    /// Per body, the sum of its contact torques' magnitudes (|lever x f| + |rolling|), N m.
    pub torque_scale: Vec<f32>,
}

/// Offset of wall keys in the history map.
pub const WALL_KEY: u32 = 0x8000_0000;

impl World {
    /// An empty world.
    pub fn new(
        gravity: Vec3,
        dt: f32,
        seed_seed: PairParams,
        seed_wall: PairParams,
        options: LawOptions,
    ) -> World {
        World {
            templates: Vec::new(),
            bodies: Vec::new(),
            walls: Vec::new(),
            gravity,
            dt,
            time: 0.0,
            steps: 0,
            seed_seed,
            seed_wall,
            options,
            history: IntMap::default(),
            contacts: 0,
            forces: Vec::new(),
            torques: Vec::new(),
            force_scale: Vec::new(),
            torque_scale: Vec::new(),
        }
    }

    /// Total spheres.
    pub fn sphere_count(&self) -> usize {
        self.bodies
            .last()
            .map(|b| (b.first_sphere as usize) + self.templates[b.template as usize].elements.len())
            .unwrap_or(0)
    }

    /// Add a template; returns its index.
    pub fn add_template(&mut self, t: ClumpTemplate) -> u32 {
        self.templates.push(t);
        (self.templates.len() - 1) as u32
    }

    /// Add a body of template `t` at `pos` with orientation `q` and velocity `vel`.
    pub fn add_body(&mut self, t: u32, pos: Vec3, q: Quat, vel: Vec3, w_body: Vec3) -> usize {
        let tpl = &self.templates[t as usize];
        let first = self.sphere_count() as u32;
        self.bodies.push(Body {
            pos,
            vel,
            q,
            w_body,
            template: t,
            mass: tpl.mass as f32,
            inertia: Vec3::new(
                tpl.inertia[0] as f32,
                tpl.inertia[1] as f32,
                tpl.inertia[2] as f32,
            ),
            first_sphere: first,
        });
        self.bodies.len() - 1
    }

    /// World positions and radii of every sphere, with their body.
    pub fn spheres(&self) -> Vec<(Vec3, f32, u32)> {
        let mut out = Vec::with_capacity(self.sphere_count());
        for (bi, b) in self.bodies.iter().enumerate() {
            for e in &self.templates[b.template as usize].elements {
                out.push((
                    b.pos + b.q * Vec3::from_array(e.offset),
                    e.radius,
                    bi as u32,
                ));
            }
        }
        out
    }

    /// Total kinetic energy, J.
    pub fn kinetic_energy(&self) -> f64 {
        self.bodies.iter().map(Body::kinetic_energy).sum()
    }

    /// Total translational kinetic energy, J.
    pub fn translational_kinetic_energy(&self) -> f64 {
        self.bodies
            .iter()
            .map(Body::translational_kinetic_energy)
            .sum()
    }

    /// Compute forces and torques on every body (world frame) for the current state,
    /// updating the contact history.
    pub fn compute_forces(&mut self) {
        let n = self.bodies.len();
        let mut force = vec![Vec3::ZERO; n];
        let mut torque = vec![Vec3::ZERO; n];
        let mut fscale = vec![0.0f32; n];
        let mut tscale = vec![0.0f32; n];
        let spheres = self.spheres();
        let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
        let cell = (2.0 * max_r).max(1e-6);
        let key = |p: Vec3| {
            (
                (p.x / cell).floor() as i32,
                (p.y / cell).floor() as i32,
                (p.z / cell).floor() as i32,
            )
        };
        // Cells hold their spheres in ascending id; each occupied cell's 27 neighbours
        // (dx, dy, dz in -1..=1, that order) are looked up once per cell, not per sphere.
        let mut index: IntMap<(i32, i32, i32), u32> = IntMap::default();
        let mut cells: Vec<Vec<u32>> = Vec::new();
        let mut cell_of = Vec::with_capacity(spheres.len());
        for (i, s) in spheres.iter().enumerate() {
            let c = *index.entry(key(s.0)).or_insert_with(|| {
                cells.push(Vec::new());
                (cells.len() - 1) as u32
            });
            cells[c as usize].push(i as u32);
            cell_of.push(c);
        }
        let mut stencils: Vec<Option<[u32; 27]>> = vec![None; cells.len()];
        let w_world: Vec<Vec3> = self.bodies.iter().map(Body::w_world).collect();
        let mut new_history: IntMap<(u32, u32), Vec3> =
            IntMap::with_capacity_and_hasher(self.history.len(), Default::default());
        let mut contacts = 0usize;
        let t = self.time as f32;
        let mut wall_hits = Vec::new();
        for (i, &(pi, ri, bi)) in spheres.iter().enumerate() {
            let bi = bi as usize;
            let body_i = &self.bodies[bi];
            let wi = w_world[bi];
            let ci = cell_of[i] as usize;
            let stencil = *stencils[ci].get_or_insert_with(|| {
                let (kx, ky, kz) = key(pi);
                let mut st = [u32::MAX; 27];
                let mut k = 0;
                for dx in -1..=1 {
                    for dy in -1..=1 {
                        for dz in -1..=1 {
                            if let Some(&c) = index.get(&(kx + dx, ky + dy, kz + dz)) {
                                st[k] = c;
                            }
                            k += 1;
                        }
                    }
                }
                st
            });
            for &c in &stencil {
                if c == u32::MAX {
                    continue;
                }
                for &j in &cells[c as usize] {
                    if j as usize <= i {
                        continue;
                    }
                    let (pj, rj, bj) = spheres[j as usize];
                    let bj = bj as usize;
                    if bj == bi {
                        continue;
                    }
                    let d = pi - pj;
                    // Most candidates are apart: a squared test (with a margin
                    // for f32 rounding) spares their square root; the exact
                    // test below decides.
                    let reach = (ri + rj) * 1.00001;
                    if d.length_squared() >= reach * reach {
                        continue;
                    }
                    let dist = d.length();
                    let overlap = ri + rj - dist;
                    if overlap <= 0.0 || dist <= 0.0 {
                        continue;
                    }
                    contacts += 1;
                    let nrm = d / dist;
                    let cp = pi - nrm * (ri - overlap * 0.5);
                    let body_j = &self.bodies[bj];
                    let wj = w_world[bj];
                    let vi = body_i.vel + wi.cross(cp - body_i.pos);
                    let vj = body_j.vel + wj.cross(cp - body_j.pos);
                    let k = (i as u32, j);
                    let mut hist = self.history.get(&k).copied().unwrap_or(Vec3::ZERO);
                    let out = hertz_mindlin(
                        &ContactInput {
                            normal: nrm,
                            overlap,
                            r_eff: ri * rj / (ri + rj),
                            m_eff: body_i.mass * body_j.mass / (body_i.mass + body_j.mass),
                            v_rel: vi - vj,
                            w_rel: wi - wj,
                            lever1: (cp - body_i.pos).length(),
                            radius1: ri,
                            radius2: rj,
                            dt: self.dt,
                        },
                        &self.seed_seed,
                        &self.options,
                        &mut hist,
                    );
                    new_history.insert(k, hist);
                    force[bi] += out.force;
                    torque[bi] += (cp - body_i.pos).cross(out.force) + out.rolling_torque;
                    force[bj] -= out.force;
                    torque[bj] += (cp - body_j.pos).cross(-out.force) - out.rolling_torque;
                    let fl = out.force.length();
                    let rl = out.rolling_torque.length();
                    fscale[bi] += fl;
                    fscale[bj] += fl;
                    tscale[bi] += (cp - body_i.pos).length() * fl + rl;
                    tscale[bj] += (cp - body_j.pos).length() * fl + rl;
                }
            }
            for (wk, wall) in self.walls.iter().enumerate() {
                wall_hits.clear();
                wall_contacts(wall, pi, ri, t, &mut wall_hits);
                for &(nrm, overlap, cp, wv, face) in wall_hits.iter() {
                    contacts += 1;
                    let vi = body_i.vel + wi.cross(cp - body_i.pos);
                    let k = (i as u32, WALL_KEY + (wk as u32) * 8 + face);
                    let mut hist = self.history.get(&k).copied().unwrap_or(Vec3::ZERO);
                    let out = hertz_mindlin(
                        &ContactInput {
                            normal: nrm,
                            overlap,
                            r_eff: ri,
                            m_eff: body_i.mass,
                            v_rel: vi - wv,
                            w_rel: wi,
                            lever1: (cp - body_i.pos).length(),
                            radius1: ri,
                            radius2: f32::INFINITY,
                            dt: self.dt,
                        },
                        &self.seed_wall,
                        &self.options,
                        &mut hist,
                    );
                    new_history.insert(k, hist);
                    force[bi] += out.force;
                    torque[bi] += (cp - body_i.pos).cross(out.force) + out.rolling_torque;
                    let fl = out.force.length();
                    fscale[bi] += fl;
                    tscale[bi] += (cp - body_i.pos).length() * fl + out.rolling_torque.length();
                }
            }
        }
        for (f, b) in force.iter_mut().zip(&self.bodies) {
            *f += self.gravity * b.mass;
        }
        self.history = new_history;
        self.contacts = contacts;
        self.forces = force;
        self.torques = torque;
        self.force_scale = fscale;
        self.torque_scale = tscale;
    }

    /// Advance one step. Stops with an error on a non-finite or exploding state.
    pub fn step(&mut self) -> Result<(), SimError> {
        self.compute_forces();
        let dt = self.dt;
        for (i, b) in self.bodies.iter_mut().enumerate() {
            b.vel += self.forces[i] / b.mass * dt;
            b.pos += b.vel * dt;
            let (q, w) = rotate_rk4(b.q, b.w_body, b.inertia, self.torques[i], dt);
            b.q = q;
            b.w_body = w;
        }
        self.time += f64::from(dt);
        self.steps += 1;
        for (i, b) in self.bodies.iter().enumerate() {
            let finite =
                b.pos.is_finite() && b.vel.is_finite() && b.w_body.is_finite() && b.q.is_finite();
            if !finite || b.vel.length() > MAX_SPEED {
                return Err(SimError::Unstable {
                    step: self.steps,
                    time: self.time,
                    body: i,
                    what: if finite { format!("moves at {:.1} m/s (> {MAX_SPEED} m/s)", b.vel.length()) } else { "has a non-finite state (NaN or inf)".into() },
                    cause: "time step too large for the stiffness (lower simulation.time_step_rayleigh_fraction) or bodies inserted overlapping".into(),
                });
            }
        }
        Ok(())
    }
}

/// Euler's equations in the body frame: I w' = t - w x (I w).
fn w_dot(w: Vec3, inertia: Vec3, t_body: Vec3) -> Vec3 {
    (t_body - w.cross(inertia * w)) / inertia
}

fn q_dot(q: Quat, w_body: Vec3) -> Quat {
    q * Quat::from_xyzw(w_body.x, w_body.y, w_body.z, 0.0) * 0.5
}

/// One RK4 step of the coupled (q, w_body) system, the world torque held constant.
pub fn rotate_rk4(q: Quat, w: Vec3, inertia: Vec3, torque_world: Vec3, dt: f32) -> (Quat, Vec3) {
    let f = |q: Quat, w: Vec3| {
        let tb = q.normalize().inverse() * torque_world;
        (q_dot(q, w), w_dot(w, inertia, tb))
    };
    let (k1q, k1w) = f(q, w);
    let (k2q, k2w) = f(q + k1q * (dt / 2.0), w + k1w * (dt / 2.0));
    let (k3q, k3w) = f(q + k2q * (dt / 2.0), w + k2w * (dt / 2.0));
    let (k4q, k4w) = f(q + k3q * dt, w + k3w * dt);
    let qn = q + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (dt / 6.0);
    let wn = w + (k1w + 2.0 * k2w + 2.0 * k3w + k4w) * (dt / 6.0);
    (qn.normalize(), wn)
}
