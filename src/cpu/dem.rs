//! The CPU reference DEM integrator: rigid multi-sphere clumps, Hertz-Mindlin contacts with
//! tangential history and rolling friction (src/physics/contact.rs), walls, candidate
//! pairs from a Verlet list (src/cpu/pairs.rs) and the time integration.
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

use crate::parallel::{BODIES_PER_CHUNK, SPHERES_PER_CHUNK};
use crate::physics::contact::{ContactInput, hertz_mindlin, yielded_overlap};
use crate::state::{
    Body, BodyTerm, Contribution, MAX_SPEED, MESH_KEY, SimError, WALL_KEY, World, wall_contacts,
};
use glam::{Quat, Vec3};

/// What every sphere's contact evaluation reads besides the world (built once a step).
struct Shared<'a> {
    /// The spheres (centre m, radius m, body), as `World::spheres` gives them.
    spheres: &'a [(Vec3, f32, u32)],
    /// Each body's angular velocity in the world frame, rad/s.
    w_world: &'a [Vec3],
    /// Each mesh's pose at this step's time.
    poses: &'a [crate::state::mesh::MeshPose],
}

/// A wall or mesh contact of one sphere: history key, unit normal towards the sphere,
/// overlap m, contact point, wall velocity there, material pair, and for a mesh
/// (mesh index, its first triangle's number, the triangle).
type SurfaceHit<'a> = (
    u32,
    Vec3,
    f32,
    Vec3,
    Vec3,
    &'a crate::physics::contact::PairParams,
    Option<(usize, u32, u32)>,
);

/// One chunk's reusable buffers for the wall and mesh queries.
#[derive(Default)]
struct Scratch<'a> {
    wall_hits: Vec<crate::state::WallHit>,
    mesh_hits: Vec<(crate::physics::triangle::MeshHit, Vec3)>,
    mesh_scratch: Vec<u32>,
    surface_hits: Vec<SurfaceHit<'a>>,
    claimed: Vec<u32>,
}

impl World {
    /// Compute forces and torques on every body (world frame) for the current state,
    /// updating the contact history.
    ///
    /// Pairs come from the candidate list (`cpu::pairs`, a Verlet list rebuilt when
    /// stale), each evaluated once in canonical order (body 1 = the smaller sphere id),
    /// spheres in ascending id, each sphere's pairs (j > i ascending) and then its walls.
    ///
    /// Each contact is evaluated (`sphere_contacts`) into a [`Contribution`] and summed
    /// in that order. On several threads, so that the result does not depend on how many
    /// there are (`parallel`), in two passes:
    /// 1. in parallel, chunk by chunk of [`SPHERES_PER_CHUNK`] spheres: each contribution
    ///    split into its bodies' terms ([`Contribution::terms`]), each term into the
    ///    chunk's list for its body's group (runs of consecutive bodies), in the order
    ///    above;
    /// 2. in parallel, group by group: each group's lists summed chunk after chunk, term
    ///    after term. Each body then gets the same f32 sums in the same order as from one
    ///    thread, which sums each contribution as it is made; so one thread and eight
    ///    give the same bits.
    ///
    /// Each chunk writes its contacts' new history into its own map in the first pass
    /// (`state::history`). A step ([`World::step`]) moves each group's bodies in the
    /// second pass, once their sums are made.
    ///
    /// The spheres, the bodies' world angular velocities and whether the candidate list
    /// is stale come from one pass over the bodies ([`World::spheres_and`]): a step is
    /// three parallel loops (and the list's build when it is stale), each a hand-off
    /// between the threads.
    pub fn compute_forces(&mut self) {
        self.forces_then_move(None);
    }

    /// [`World::compute_forces`], then, with `dt`, every body moved by one step of `dt`
    /// under its force and torque ([`integrate`]); on several threads, each group of
    /// bodies as soon as its sums are made (in the same pass). The first body left in a
    /// bad state ([`sound`]), if any.
    fn forces_then_move(&mut self, dt: Option<f32>) -> Option<usize> {
        let n = self.bodies.len();
        // One pass over the bodies: their spheres, and with each chunk's, its bodies' world
        // angular velocities and whether a listed sphere of it has moved (cpu::pairs).
        let (spheres, made) = self.spheres_and(|c, first, part| {
            let bodies = self.bodies.iter().skip(c * BODIES_PER_CHUNK);
            let w: Vec<Vec3> = bodies.take(BODIES_PER_CHUNK).map(Body::w_world).collect();
            (w, self.candidates.moved(first, part))
        });
        let moved = made.iter().any(|m| m.1);
        let w_world: Vec<Vec3> = made.into_iter().flat_map(|m| m.0).collect();
        self.candidates
            .refresh_moved(&spheres, moved, &self.threads);
        let t_f64 = self.time;
        let poses: Vec<crate::state::mesh::MeshPose> =
            self.meshes.iter().map(|m| m.posed(t_f64)).collect();
        let ctx = Shared {
            spheres: &spheres,
            w_world: &w_world,
            poses: &poses,
        };
        // Each chunk of spheres writes its contacts' history into its own map (the maps
        // of two steps ago, emptied: no allocation in the steady state).
        let n_chunks = spheres.len().div_ceil(SPHERES_PER_CHUNK);
        let mut bad = None;
        let mut maps = std::mem::take(&mut self.history_spare).take_chunks(n_chunks);
        let sums = if self.threads.count() == 1 {
            // One thread: each contribution is summed as it is made (the same sums in the
            // same order as below, without storing the lists).
            let mut sums = Sums::new(n);
            let mut scratch = Scratch::default();
            for i in 0..spheres.len() {
                let h = &mut maps[i / SPHERES_PER_CHUNK];
                self.sphere_contacts(i, &ctx, &mut scratch, &mut |c| {
                    h.insert(c.key, c.history);
                    sums.add(c);
                });
            }
            sums.add_gravity(&self.bodies, self.gravity);
            if let Some(dt) = dt {
                bad = integrate(&mut self.bodies, 0, &sums.force, &sums.torque, dt);
            }
            sums
        } else {
            // Each chunk sorts its contributions' body terms by the group of bodies they
            // go to (in the order it makes them), so that each group can then sum its
            // bodies' terms on its own, chunk after chunk: each body's terms in the order
            // one thread adds them.
            let groups = GroupOf::new(n);
            let mut chunks: Vec<_> = std::mem::take(&mut self.contributions)
                .into_iter()
                .chain(std::iter::repeat_with(Vec::new))
                .take(n_chunks)
                .zip(maps.drain(..))
                .map(|(buckets, h)| (buckets, h, 0usize))
                .collect();
            let this = &*self;
            self.threads
                .for_each_slot(&mut chunks, |c, (buckets, h, count)| {
                    buckets.resize_with(groups.count, Vec::new);
                    buckets.iter_mut().for_each(Vec::clear);
                    *count = 0;
                    let mut scratch = Scratch::default();
                    let first = c * SPHERES_PER_CHUNK;
                    for i in first..(first + SPHERES_PER_CHUNK).min(spheres.len()) {
                        this.sphere_contacts(i, &ctx, &mut scratch, &mut |c| {
                            h.insert(c.key, c.history);
                            *count += 1;
                            let (mine, other) = c.terms();
                            buckets[groups.of(mine.body)].push(mine);
                            if let Some(t) = other {
                                buckets[groups.of(t.body)].push(t);
                            }
                        });
                    }
                });
            // Each group's bodies, to move them once their sums are made.
            let mut parts: Vec<(&mut [Body], Option<Sums>, Option<usize>)> = Vec::new();
            let mut rest = self.bodies.as_mut_slice();
            for g in 0..groups.count {
                let len = groups.first(g + 1).min(n) - groups.first(g).min(n);
                let (mine, tail) = rest.split_at_mut(len);
                parts.push((mine, None, None));
                rest = tail;
            }
            let gravity = self.gravity;
            self.threads
                .for_each_slot(&mut parts, |g, (bodies, sums, bad)| {
                    let first = groups.first(g).min(n);
                    let mut s = Sums::range(first, first + bodies.len());
                    for (buckets, _, _) in &chunks {
                        buckets[g].iter().for_each(|t| s.add_term(t));
                    }
                    s.add_gravity(bodies, gravity);
                    if let Some(dt) = dt {
                        *bad = integrate(bodies, first, &s.force, &s.torque, dt);
                    }
                    *sums = Some(s);
                });
            bad = parts.iter().find_map(|p| p.2);
            let parts = parts.into_iter().map(|p| p.1.expect("every group ran"));
            let mut sums = Sums::range(0, 0);
            parts.into_iter().for_each(|p| sums.append(p));
            sums.contacts = chunks.iter().map(|c| c.2).sum();
            let (lists, filled): (Vec<_>, Vec<_>) =
                chunks.into_iter().map(|(b, h, _)| (b, h)).unzip();
            self.contributions = lists;
            maps = filled;
            sums
        };
        let new_history = crate::state::History::from_chunks(maps);
        let Sums {
            contacts,
            force,
            torque,
            fscale,
            tscale,
            fround,
            tround,
            ..
        } = sums;
        self.history_spare = std::mem::replace(&mut self.history, new_history);
        self.contacts = contacts;
        self.forces = force;
        self.torques = torque;
        self.force_scale = fscale;
        self.torque_scale = tscale;
        self.force_rounding = fround;
        self.torque_rounding = tround;
        bad
    }
}

/// The groups of bodies whose sums the threads make apart (several threads): runs of
/// consecutive bodies, about [`BODIES_PER_CHUNK`] each (fewer and the lists are many and
/// short) and at most 64 (each chunk keeps a list per group: a dense bed of 1M spheres
/// took 307 MB at 2 threads with 256 groups, 238 MB with 64), cut by the body count alone.
struct GroupOf {
    count: usize,
    per: usize,
}

impl GroupOf {
    fn new(bodies: usize) -> GroupOf {
        let count = bodies.div_ceil(BODIES_PER_CHUNK).clamp(1, 64);
        GroupOf {
            count,
            per: bodies.div_ceil(count).max(1),
        }
    }

    /// The group of body `b`.
    fn of(&self, b: u32) -> usize {
        b as usize / self.per
    }

    /// The first body of group `g` (the body count for the group after the last).
    fn first(&self, g: usize) -> usize {
        g * self.per
    }
}

/// The per-body sums of one step's contributions (see [`World::compute_forces`]), for
/// the bodies `first..first + len`.
struct Sums {
    contacts: usize,
    first: usize,
    force: Vec<Vec3>,
    torque: Vec<Vec3>,
    fscale: Vec<f32>,
    tscale: Vec<f32>,
    fround: Vec<f32>,
    tround: Vec<f32>,
}

impl Sums {
    /// Nothing summed yet, for `n` bodies.
    fn new(n: usize) -> Sums {
        Sums::range(0, n)
    }

    /// Nothing summed yet, for the bodies `first..end`.
    fn range(first: usize, end: usize) -> Sums {
        let n = end.saturating_sub(first);
        Sums {
            contacts: 0,
            first,
            force: vec![Vec3::ZERO; n],
            torque: vec![Vec3::ZERO; n],
            fscale: vec![0.0f32; n],
            tscale: vec![0.0f32; n],
            fround: vec![0.0f32; n],
            tround: vec![0.0f32; n],
        }
    }

    /// Add one contribution (in the oracle's order: see [`World::compute_forces`]): its
    /// first body's terms, then its second body's.
    fn add(&mut self, c: &Contribution) {
        self.contacts += 1;
        let (mine, other) = c.terms();
        self.add_term(&mine);
        if let Some(t) = other {
            self.add_term(&t);
        }
    }

    /// Add one body's terms.
    fn add_term(&mut self, t: &BodyTerm) {
        let b = t.body as usize - self.first;
        self.force[b] += t.force;
        self.torque[b] += t.torque;
        self.fscale[b] += t.force_len;
        self.tscale[b] += t.torque_scale;
        self.fround[b] += t.rounding;
        self.tround[b] += t.torque_rounding;
    }

    /// Each body's weight added to its force, after its contacts (`bodies`: these
    /// sums' bodies).
    fn add_gravity(&mut self, bodies: &[Body], gravity: Vec3) {
        for (f, b) in self.force.iter_mut().zip(bodies) {
            *f += gravity * b.mass;
        }
    }

    /// The sums of the bodies after these.
    fn append(&mut self, next: Sums) {
        self.contacts += next.contacts;
        self.force.extend(next.force);
        self.torque.extend(next.torque);
        self.fscale.extend(next.fscale);
        self.tscale.extend(next.tscale);
        self.fround.extend(next.fround);
        self.tround.extend(next.tround);
    }
}

impl World {
    /// The contacts of sphere `i` (its pairs (i, j > i) in ascending j, then its walls,
    /// then its mesh walls), evaluated against the current state and the last step's
    /// history, handed to `out` in that order.
    ///
    /// Long by design (about 150 lines): it is the oracle the shaders are read against,
    /// so the pair loop and the wall loop stay in one piece in the order their
    /// contributions are summed (which fixes the f32 result). The stage mirrors in
    /// `cpu::forces` and `cpu::integrate` are the per-stage view.
    fn sphere_contacts<'a>(
        &'a self,
        i: usize,
        ctx: &Shared,
        scratch: &mut Scratch<'a>,
        out: &mut impl FnMut(&Contribution),
    ) {
        let Scratch {
            wall_hits,
            mesh_hits,
            mesh_scratch,
            surface_hits,
            claimed,
        } = scratch;
        let spheres = ctx.spheres;
        let t = self.time as f32;
        let (pi, ri, bi) = spheres[i];
        let body = bi;
        let bi = bi as usize;
        let body_i = &self.bodies[bi];
        let wi = ctx.w_world[bi];
        // Pairs (i, j > i) in ascending j: the candidates that may touch (cpu::pairs).
        for &j in self.candidates.partners(i) {
            let (pj, rj, bj) = spheres[j as usize];
            let other = bj;
            let bj = bj as usize;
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
            let nrm = d / dist;
            let cp = pi - nrm * (ri - overlap * 0.5);
            let body_j = &self.bodies[bj];
            let wj = ctx.w_world[bj];
            let vi = body_i.vel + wi.cross(cp - body_i.pos);
            let vj = body_j.vel + wj.cross(cp - body_j.pos);
            let k = (i as u32, j);
            let mut hist = self.history.get(&k).copied().unwrap_or_default();
            let res = hertz_mindlin(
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
            let fl = res.force.length();
            let rl = res.rolling_torque.length();
            // The overlap is r_i + r_j less a centre distance: one ulp of that length.
            let rnd = fl * 1.5 * f32::EPSILON * (ri + rj) / overlap;
            out(&Contribution {
                body,
                other,
                force: res.force,
                torque: (cp - body_i.pos).cross(res.force) + res.rolling_torque,
                torque_other: (cp - body_j.pos).cross(-res.force) - res.rolling_torque,
                force_len: fl,
                torque_scale: (cp - body_i.pos).length() * fl + rl,
                torque_scale_other: (cp - body_j.pos).length() * fl + rl,
                rounding: rnd,
                torque_rounding: rnd * (cp - body_i.pos).length(),
                torque_rounding_other: rnd * (cp - body_j.pos).length(),
                key: k,
                history: hist,
            });
        }
        // Walls, then mesh walls, each contact as (history key, unit normal towards
        // the sphere, overlap, contact point, wall velocity there, material pair).
        surface_hits.clear();
        for (wk, wall) in self.walls.iter().enumerate() {
            wall_hits.clear();
            wall_contacts(wall, pi, ri, t, wall_hits);
            for &(nrm, overlap, cp, wv, face) in wall_hits.iter() {
                let key = WALL_KEY + (wk as u32) * 8 + face;
                surface_hits.push((key, nrm, overlap, cp, wv, &self.seed_wall, None));
            }
        }
        let mut first_triangle = 0u32;
        for (m, (mesh, pose)) in self.meshes.iter().zip(ctx.poses).enumerate() {
            mesh_hits.clear();
            mesh.contacts_posed(pose, pi, ri, mesh_scratch, mesh_hits);
            let pair = mesh.pair.as_ref().unwrap_or(&self.seed_wall);
            for &(hit, wv) in mesh_hits.iter() {
                let key = MESH_KEY + first_triangle + hit.triangle;
                let on = Some((m, first_triangle, hit.triangle));
                // A compliant mesh: the law sees at most its yield overlap.
                let overlap = yielded_overlap(hit.overlap, mesh.yield_force, pair.e_star, ri);
                surface_hits.push((key, hit.normal, overlap, hit.point, wv, pair, on));
            }
            first_triangle += mesh.triangles() as u32;
        }
        claimed.clear();
        for &(key, nrm, overlap, cp, wv, pair, on) in surface_hits.iter() {
            let vi = body_i.vel + wi.cross(cp - body_i.pos);
            let k = (i as u32, key);
            let mut hist = match self.history.get(&k) {
                // (A zero spring is no spring: the GPU stores only non-zero ones.)
                Some(h) if !h.is_zero() => *h,
                // A new mesh contact carries on a neighbour's spring (one that slid
                // across an edge or a corner): see `state::mesh::spring_source`.
                _ => on
                    .and_then(|(m, first, tri)| {
                        let src = crate::state::mesh::spring_source(&self.meshes[m], tri, |o| {
                            let key = MESH_KEY + first + o;
                            !claimed.contains(&key)
                                && !surface_hits.iter().any(|h| h.0 == key)
                                && self
                                    .history
                                    .get(&(i as u32, key))
                                    .is_some_and(|h| !h.is_zero())
                        })?;
                        claimed.push(MESH_KEY + first + src);
                        self.history
                            .get(&(i as u32, MESH_KEY + first + src))
                            .copied()
                    })
                    .unwrap_or_default(),
            };
            let res = hertz_mindlin(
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
                pair,
                &self.options,
                &mut hist,
            );
            let fl = res.force.length();
            // A wall's distance comes from the coordinates themselves.
            let ulp = f32::EPSILON * pi.abs().max(cp.abs()).max_element();
            let rnd = fl * 1.5 * ulp / overlap;
            out(&Contribution {
                body,
                other: Contribution::SURFACE,
                force: res.force,
                torque: (cp - body_i.pos).cross(res.force) + res.rolling_torque,
                torque_other: Vec3::ZERO,
                force_len: fl,
                torque_scale: (cp - body_i.pos).length() * fl + res.rolling_torque.length(),
                torque_scale_other: 0.0,
                rounding: rnd,
                torque_rounding: rnd * (cp - body_i.pos).length(),
                torque_rounding_other: 0.0,
                key: k,
                history: hist,
            });
        }
    }

    /// Advance one step. Stops with an error on a non-finite or exploding state.
    pub fn step(&mut self) -> Result<(), SimError> {
        let dt = self.dt;
        let bad = self.forces_then_move(Some(dt));
        self.time += f64::from(dt);
        self.steps += 1;
        if let Some(i) = bad {
            let b = &self.bodies[i];
            let finite =
                b.pos.is_finite() && b.vel.is_finite() && b.w_body.is_finite() && b.q.is_finite();
            return Err(SimError::Unstable {
                step: self.steps,
                time: self.time,
                body: i,
                what: if finite {
                    format!("moves at {:.1} m/s (> {MAX_SPEED} m/s)", b.vel.length())
                } else {
                    "has a non-finite state (NaN or inf)".into()
                },
                cause: self.unstable_cause(),
            });
        }
        Ok(())
    }
}

/// Move `bodies` (the world's from body `first` on) by one step of `dt` under their
/// summed world-frame `force` (N) and `torque` (N m), each on its own: semi-implicit
/// Euler for the centre, RK4 for the orientation and body-frame spin ([`rotate_rk4`]).
/// The first (world index) left in a bad state ([`sound`]), if any.
fn integrate(
    bodies: &mut [Body],
    first: usize,
    force: &[Vec3],
    torque: &[Vec3],
    dt: f32,
) -> Option<usize> {
    let mut bad = None;
    for (k, b) in bodies.iter_mut().enumerate() {
        b.vel += force[k] / b.mass * dt;
        b.pos += b.vel * dt;
        let (q, w) = rotate_rk4(b.q, b.w_body, b.inertia, torque[k], dt);
        b.q = q;
        b.w_body = w;
        if bad.is_none() && !sound(b) {
            bad = Some(first + k);
        }
    }
    bad
}

/// A body's state is finite and below [`MAX_SPEED`].
fn sound(b: &Body) -> bool {
    let finite = b.pos.is_finite() && b.vel.is_finite() && b.w_body.is_finite() && b.q.is_finite();
    finite && b.vel.length() <= MAX_SPEED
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
