//! The simulation state both engines advance and every layer above them reads: the world
//! (clump templates, bodies, walls, materials, contact history), its walls' geometry, and
//! the errors a step can end in. The CPU reference's integrator (`crate::cpu::dem`) and
//! the GPU runner (`crate::gpu::dem`, whose mirrors are these worlds) both work on it; the
//! scene layer builds it. It depends only on the contact law's parameter types.

use crate::parallel::BODIES_PER_CHUNK;
use crate::physics::contact::{ContactHistory, LawOptions, PairParams};
use glam::{Quat, Vec3};
use serde::Serialize;

pub mod history;
pub mod mesh;
pub use history::{ContactKey, History};
pub use mesh::{MeshMotion, MeshWall, TriGrid};

/// One sphere of a clump, in the body (principal) frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Element {
    /// Centre relative to the clump's centre of mass, m.
    pub offset: [f32; 3],
    /// Radius, m.
    pub radius: f32,
}

/// A clump template with its mass properties.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct ClumpTemplate {
    /// Spheres, body frame.
    pub elements: Vec<Element>,
    /// Density used, kg/m^3.
    pub density: f64,
    /// Volume of the sphere union, m^3.
    pub volume: f64,
    /// Mass = density x union volume, kg.
    pub mass: f64,
    /// Principal moments of inertia about the centre of mass, kg m^2 (ascending).
    pub inertia: [f64; 3],
    /// Volume of the shape approximated (pi/4 L W T), m^3.
    pub shape_volume: f64,
    /// (union - shape) / shape.
    pub volume_error: f64,
    /// Extents of the union along the principal axes, sorted descending, m.
    pub extents: [f64; 3],
    /// Extents of the shape (L, W, T sorted descending), m.
    pub shape_extents: [f64; 3],
    /// Relative extents errors, same order.
    pub extents_error: [f64; 3],
    /// Estimated relative error of the voxel integration of the volume.
    pub integration_error: f64,
}

impl ClumpTemplate {
    /// The spheres' summed volume over the clump's (union) volume: 1 for one sphere,
    /// several for spheres heaped on each other, whose clump pairs then touch at several
    /// sphere contacts at once (see [`OVERLAP_HINT`]).
    pub fn sphere_overlap(&self) -> f64 {
        let sum: f64 = self
            .elements
            .iter()
            .map(|e| 4.0 / 3.0 * std::f64::consts::PI * f64::from(e.radius).powi(3))
            .sum();
        sum / self.volume.max(f64::MIN_POSITIVE)
    }
}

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
            let rho_sq = rel.x * rel.x + rel.y * rel.y;
            // A sphere well inside the bore or above or below the tube cannot touch it (its
            // distance to the tube is at least r0 - rho, za - z or z - zt): skip the exact
            // test. The margin of 1e-4 r keeps every decision the exact test would make.
            let m = r * 1.0001;
            let bore = inner_radius - m;
            if (bore > 0.0 && rho_sq < bore * bore) || zb - c.z > m || c.z - (zb + height) > m {
                return;
            }
            let rho = rho_sq.sqrt();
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

impl World {
    /// The likely cause of a blow-up of this world, for [`SimError::Unstable`]. With
    /// cohesion and rolling friction both on it names their interplay: the constant
    /// directional rolling torque is mu_r times a normal force that cohesion makes many seed
    /// weights, and it reverses with the spin, so each step jolts the seeds' spins by
    /// torque dt / inertia. Measured on the 30-seed rig (tests/data/tiny_calibration.toml)
    /// at k = 2e5 J/m^3: 3 of 3 runs blew up at 0.4 Rayleigh times (0 of 3 with rolling
    /// friction off), 0 of 4 at 0.2; at 3e5 and 0.2 the fills never came to rest. At 0.4
    /// Rayleigh times, seeds 1-6: the CDT blew up 6 of 6 at 2e5 and 6 of 6 at 3e5; the
    /// EPSD law (a rolling spring, no reversal) none (one 3e5 run ran out of time lifting).
    pub fn unstable_cause(&self) -> String {
        let base = "time step too large for the stiffness (lower simulation.time_step_rayleigh_fraction) or bodies inserted overlapping";
        let k = self.seed_seed.cohesion.max(self.seed_wall.cohesion);
        let cdt =
            self.options.rolling_model == crate::config::RollingModel::ConstantDirectionalTorque;
        if k > 0.0 && cdt && self.seed_seed.mu_r.max(self.seed_wall.mu_r) > 0.0 {
            format!(
                "{base}; with cohesion (k = {k:.3e} J/m^3) and the constant directional rolling torque both on, the rolling torques (mu_r times normal forces that cohesion makes many seed weights) reverse the spins every step: lower the time step (0.2 Rayleigh times held at k = 2e5 J/m^3 on the 30-seed rig, 0.4 did not), lower the cohesion, or use the spring rolling law (effects.rolling_friction.model = \"elastic_plastic_spring_dashpot\", which held k = 2e5 and 3e5 J/m^3 at 0.4 Rayleigh times on that rig where this law blew up in 12 of 12 runs)"
            )
        } else if self.sphere_overlap() > OVERLAP_HINT {
            // Ring 15 (paper rig, t = 0.26 s) and ring 25 (bulk test) blew up at 0.2
            // Rayleigh times; ring 9 and the inscribed layouts (whose smallest spheres
            // already halve the step) did not.
            format!(
                "{base}; the clumps' spheres overlap heavily (their volumes sum to {:.1} times the clump's): two clumps touch at several sphere contacts at once, whose stiffnesses add, while each sphere carries a fraction of a sphere's mass: lower the time step for this template (ring 15 and ring 25 blew up at 0.2 Rayleigh times; `gpudem templates` shows the inscribed layouts' steps)",
                self.sphere_overlap()
            )
        } else if self.options.rolling_damping > 0.75 {
            // Measured on the 30-seed rig at 0.2 Rayleigh times, EPSD, 48 seeds per ratio:
            // none blew up at eta_r = 0, 0.25, 0.5 or 0.75, 1 of 48 at 1.0 (that one ran at 0.1).
            format!(
                "{base}; the EPSD rolling dashpot at eta_r = {} is integrated explicitly, and a clump with several contacts sums their dashpots: lower the time step or effects.rolling_friction.viscous_damping (on the 30-seed rig at 0.2 Rayleigh times 1 of 48 runs blew up at 1.0 and ran at 0.1 Rayleigh times, none of 48 at 0.75 or below)",
                self.options.rolling_damping
            )
        } else {
            base.to_string()
        }
    }
}

/// Above this ratio of the spheres' summed volume to the clump's, [`World::unstable_cause`]
/// names the clumps' overlap. The paper seed's templates at 0.2 Rayleigh times: ring 9
/// (3.1) and inscribed 15 and 25 (3.8 and 3.3, at their halved steps) held; ring 15 (5.0)
/// and ring 25 (8.3) blew up.
pub const OVERLAP_HINT: f64 = 4.5;

/// The reference world.
#[derive(Clone)]
pub struct World {
    /// Clump templates.
    pub templates: Vec<ClumpTemplate>,
    /// Bodies.
    pub bodies: Vec<Body>,
    /// Walls.
    pub walls: Vec<Wall>,
    /// Mesh walls (both engines: `physics::triangle` on the CPU reference,
    /// `shaders/shared/mesh.wgsl` on the GPU pipeline).
    pub meshes: Vec<MeshWall>,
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
    /// History per contact (tangential displacement; the rolling spring under EPSD),
    /// keyed (sphere a, sphere b) with a < b, (sphere, WALL_KEY + wall * 8 + face) for
    /// walls, or (sphere, MESH_KEY + triangle) for mesh walls (triangles numbered on
    /// through the meshes in order); kept per chunk of spheres (`state::history`).
    pub history: History,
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
    /// Per body, how much its contact force moves if every overlap moves by one f32 ulp
    /// of the length it is the difference of (sum over contacts of 1.5 |F| ulp / overlap,
    /// N: Hertz goes as overlap^1.5): what another engine's rounding of a barely touching
    /// contact may change (parity tolerances add it; see `cpu::forces::SphereLoad`).
    pub force_rounding: Vec<f32>,
    /// The same for its torque (each contact's term times its lever), N m.
    pub torque_rounding: Vec<f32>,
    /// The CPU reference's candidate pairs (a cache: rebuilt when stale, never changes a
    /// result; see `cpu::pairs`).
    pub candidates: CandidatePairs,
    /// The threads the CPU reference steps this world on (one by default; never changes
    /// a result: see `parallel`). Set with [`World::set_threads`].
    pub threads: crate::parallel::Threads,
    /// The history maps of the step before the last, kept for the force pass to refill
    /// (their room reused: `cpu::dem`).
    pub history_spare: History,
    /// The force pass's body terms, per chunk of spheres and group of bodies (reused
    /// buffers of `World::compute_forces` on several threads; their contents are the
    /// last step's).
    pub contributions: Vec<Vec<Vec<BodyTerm>>>,
}

/// Candidate contact pairs of the CPU reference (a Verlet list; built and used by
/// `cpu::pairs` and `World::compute_forces`): per sphere i, the spheres j > i of other
/// bodies within r_i + r_j + `skin` when it was built, ascending.
#[derive(Clone, Debug)]
pub struct CandidatePairs {
    /// Skin as a fraction of the largest sphere radius (default
    /// [`CandidatePairs::SKIN_FRACTION`]); only speed depends on it.
    pub skin_fraction: f32,
    /// Offsets into `partners`: sphere i's are `partners[start[i]..start[i + 1]]`.
    pub start: Vec<u32>,
    /// Partner sphere indices.
    pub partners: Vec<u32>,
    /// The spheres (centre m, radius m, body) it was built from.
    pub built: Vec<(Vec3, f32, u32)>,
    /// Skin, m.
    pub skin: f32,
    /// Builds so far.
    pub builds: u64,
    /// Appends so far (new spheres' pairs added to a valid list).
    pub appends: u64,
}

impl CandidatePairs {
    /// Default skin fraction: larger lists against fewer rebuilds. Measured (December 2026,
    /// one thread, `gpudem bench`): the paper's tall scene, first 0.3 s, 4.3e6, 5.5e6,
    /// 6.8e6, 7.4e6 and 7.5e6 sphere-steps/s at 0.15, 0.3, 0.5, 0.8 and 1.2; a resting bed
    /// of 10,000 spheres 6.9e6 at 0.3 and 0.8, 6.3e6 at 1.2.
    pub const SKIN_FRACTION: f32 = 0.8;
}

impl Default for CandidatePairs {
    fn default() -> Self {
        CandidatePairs {
            skin_fraction: Self::SKIN_FRACTION,
            start: Vec::new(),
            partners: Vec::new(),
            built: Vec::new(),
            skin: 0.0,
            builds: 0,
            appends: 0,
        }
    }
}

/// One contact's share of the sums, as `World::compute_forces` (`cpu::dem`) evaluates it:
/// every product is formed where the contact is evaluated, so that summing only adds, in
/// the order the oracle fixes (as it is made on one thread, afterwards on several).
#[derive(Clone, Copy, Debug)]
pub struct Contribution {
    /// Body of the sphere whose contact this is (body 1).
    pub body: u32,
    /// Body 2 of a particle pair; [`Contribution::SURFACE`] for a wall or mesh contact.
    pub other: u32,
    /// Force on body 1, N (body 2 gets the opposite).
    pub force: Vec3,
    /// Torque on body 1 about its centre (lever x force + rolling torque), N m.
    pub torque: Vec3,
    /// Torque on body 2 about its centre, N m (pairs only).
    pub torque_other: Vec3,
    /// |force|, N: each body's `force_scale` term.
    pub force_len: f32,
    /// Body 1's `torque_scale` term, N m.
    pub torque_scale: f32,
    /// Body 2's `torque_scale` term, N m (pairs only).
    pub torque_scale_other: f32,
    /// Each body's `force_rounding` term, N.
    pub rounding: f32,
    /// Body 1's `torque_rounding` term, N m.
    pub torque_rounding: f32,
    /// Body 2's `torque_rounding` term, N m (pairs only).
    pub torque_rounding_other: f32,
    /// The contact's history key and its updated history.
    pub key: (u32, u32),
    /// Its history after this step.
    pub history: ContactHistory,
}

impl Contribution {
    /// `other` of a wall or mesh contact.
    pub const SURFACE: u32 = u32::MAX;

    /// What it adds to each of its bodies: the first body's terms, and the second's for
    /// a pair (the opposite force).
    pub fn terms(&self) -> (BodyTerm, Option<BodyTerm>) {
        let mine = BodyTerm {
            body: self.body,
            force: self.force,
            torque: self.torque,
            force_len: self.force_len,
            torque_scale: self.torque_scale,
            rounding: self.rounding,
            torque_rounding: self.torque_rounding,
        };
        let other = (self.other != Contribution::SURFACE).then(|| BodyTerm {
            body: self.other,
            force: -self.force,
            torque: self.torque_other,
            force_len: self.force_len,
            torque_scale: self.torque_scale_other,
            rounding: self.rounding,
            torque_rounding: self.torque_rounding_other,
        });
        (mine, other)
    }
}

/// One body's share of a [`Contribution`]: what it adds to that body's force, torque and
/// their scales (the force already signed for it).
#[derive(Debug, Clone, Copy)]
pub struct BodyTerm {
    /// The body.
    pub body: u32,
    /// Force on it, N.
    pub force: Vec3,
    /// Torque on it about its centre, N m.
    pub torque: Vec3,
    /// Its `force_scale` term, N.
    pub force_len: f32,
    /// Its `torque_scale` term, N m.
    pub torque_scale: f32,
    /// Its `force_rounding` term, N.
    pub rounding: f32,
    /// Its `torque_rounding` term, N m.
    pub torque_rounding: f32,
}

/// Offset of wall keys in the history map.
pub const WALL_KEY: u32 = 0x8000_0000;

/// Offset of mesh-triangle keys in the history map (2^30 triangles above it).
pub const MESH_KEY: u32 = 0xC000_0000;

impl World {
    /// Move this world out, leaving an empty one with the same gravity, time step and
    /// laws in its place (a scene hands its built world to an engine this way).
    pub fn take(&mut self) -> World {
        let empty = World::new(
            self.gravity,
            self.dt,
            self.seed_seed,
            self.seed_wall,
            self.options,
        );
        std::mem::replace(self, empty)
    }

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
            meshes: Vec::new(),
            gravity,
            dt,
            time: 0.0,
            steps: 0,
            seed_seed,
            seed_wall,
            options,
            history: History::default(),
            contacts: 0,
            forces: Vec::new(),
            torques: Vec::new(),
            force_scale: Vec::new(),
            torque_scale: Vec::new(),
            force_rounding: Vec::new(),
            torque_rounding: Vec::new(),
            candidates: CandidatePairs::default(),
            threads: crate::parallel::Threads::default(),
            history_spare: History::default(),
            contributions: Vec::new(),
        }
    }

    /// Step this world on `count` threads (1: the calling thread). The result does not
    /// depend on it (`parallel`); only the wall time does.
    pub fn set_threads(&mut self, count: usize) -> anyhow::Result<()> {
        if count != self.threads.count() {
            self.threads = crate::parallel::Threads::new(count)?;
        }
        Ok(())
    }

    /// The largest ratio, over the templates, of the spheres' summed volume to the clump's
    /// (union) volume: 1 for one sphere, below 1 for spheres that barely touch, several for
    /// spheres heaped on each other. 0 without templates.
    pub fn sphere_overlap(&self) -> f64 {
        self.templates
            .iter()
            .map(ClumpTemplate::sphere_overlap)
            .fold(0.0, f64::max)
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
        self.spheres_and(|_, _, _| ()).0
    }

    /// [`World::spheres`], made chunk by chunk of [`BODIES_PER_CHUNK`] bodies on the
    /// world's threads, each chunk writing its own part of the list (from its first body's
    /// first sphere), and `f(c, first, part)` for each chunk c, the index of its first
    /// sphere and its part of the list, on the same thread just after: the list, and each
    /// chunk's `f` in chunk order (the same for every thread count).
    pub fn spheres_and<T: Send>(
        &self,
        f: impl Fn(usize, usize, &[(Vec3, f32, u32)]) -> T + Sync,
    ) -> (Vec<(Vec3, f32, u32)>, Vec<T>) {
        let mut out = vec![(Vec3::ZERO, 0.0, 0); self.sphere_count()];
        let chunks = self.bodies.len().div_ceil(BODIES_PER_CHUNK);
        let mut parts = Vec::with_capacity(chunks);
        let mut rest = out.as_mut_slice();
        for c in 0..chunks {
            let first = self.bodies[c * BODIES_PER_CHUNK].first_sphere as usize;
            let end = self
                .bodies
                .get((c + 1) * BODIES_PER_CHUNK)
                .map_or(self.sphere_count(), |b| b.first_sphere as usize);
            let (part, tail) = rest.split_at_mut(end - first);
            parts.push((first, part, None));
            rest = tail;
        }
        self.threads
            .for_each_slot(&mut parts, |c, (first, part, made)| {
                let mut k = 0;
                for (bi, b) in self
                    .bodies
                    .iter()
                    .enumerate()
                    .skip(c * BODIES_PER_CHUNK)
                    .take(BODIES_PER_CHUNK)
                {
                    for e in &self.templates[b.template as usize].elements {
                        part[k] = (
                            b.pos + b.q * Vec3::from_array(e.offset),
                            e.radius,
                            bi as u32,
                        );
                        k += 1;
                    }
                }
                *made = Some(f(c, *first, part));
            });
        let made = parts
            .into_iter()
            .map(|(_, _, m)| m.expect("every chunk ran"))
            .collect();
        (out, made)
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
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// An empty world under gravity (seed-like pair parameters, EDEM's CDT rolling law),
    /// for unit tests here and in other modules.
    pub(crate) fn world(mu_r: f32, cohesion: f32) -> World {
        let p = PairParams {
            e_star: 2.4e6,
            g_star: 0.9e6,
            beta: -0.3,
            mu_s: 0.7,
            mu_r,
            cohesion,
        };
        World::new(
            Vec3::new(0.0, 0.0, -9.81),
            1e-5,
            p,
            p,
            LawOptions {
                rolling_model: crate::config::RollingModel::ConstantDirectionalTorque,
                rolling_radius: crate::config::RollingRadius::ContactDistance,
                rolling_torsion: true,
                clamp_attractive: false,
                tangential_limit: crate::config::TangentialLimit::SpringAndDamping,
                rolling_damping: 0.0,
            },
        )
    }

    /// The blow-up message names the cohesion and rolling-friction interplay only when
    /// both are on under the CDT (it is the measured cause there, and misleading
    /// elsewhere), and then suggests the spring law.
    /// The cylinder test's early-out (a sphere well inside the bore, above or below the
    /// tube) keeps every contact: a 2 mm sphere whose gap to the bore, the rim or the
    /// bottom is 0.999 of its radius touches, at 1.001 it does not.
    #[test]
    fn the_cylinder_early_out_keeps_the_contacts_at_its_edges() {
        let wall = Wall::Cylinder {
            axis: [0.0, 0.0],
            z0: 0.01,
            height: 0.1,
            inner_radius: 0.0165,
            thickness: 0.002,
            velocity: Vec3::ZERO,
            start_time: 0.0,
        };
        let r = 0.002f32;
        let ring = 0.0165 + 0.001; // mid-wall radius
        let cases = [
            // inside the bore, facing the inner face
            (Vec3::new(0.0165 - 0.999 * r, 0.0, 0.05), true),
            (Vec3::new(0.0165 - 1.001 * r, 0.0, 0.05), false),
            // above the rim, below the bottom
            (Vec3::new(0.0, ring, 0.11 + 0.999 * r), true),
            (Vec3::new(0.0, ring, 0.11 + 1.001 * r), false),
            (Vec3::new(ring, 0.0, 0.01 - 0.999 * r), true),
            (Vec3::new(ring, 0.0, 0.01 - 1.001 * r), false),
        ];
        for (c, touches) in cases {
            let mut hits = Vec::new();
            wall_contacts(&wall, c, r, 0.0, &mut hits);
            assert_eq!(!hits.is_empty(), touches, "sphere at {c}");
        }
    }

    #[test]
    fn an_unstable_cohesive_rolling_world_names_its_likely_cause() {
        let both = world(0.5, 2.0e5).unstable_cause();
        assert!(both.contains("cohesion (k = 2.000e5 J/m^3)") && both.contains("rolling"));
        assert!(both.contains("elastic_plastic_spring_dashpot"), "{both}");
        // Under the spring law the CDT's reversal is not the cause: no such advice.
        let mut epsd = world(0.5, 2.0e5);
        epsd.options.rolling_model = crate::config::RollingModel::ElasticPlasticSpringDashpot;
        let c = epsd.unstable_cause();
        assert!(
            !c.contains("cohesion") && c.starts_with("time step too large"),
            "{c}"
        );
        for (mu_r, k) in [(0.5, 0.0), (0.0, 2.0e5), (0.0, 0.0)] {
            let c = world(mu_r, k).unstable_cause();
            assert!(!c.contains("cohesion"), "mu_r {mu_r}, k {k}: {c}");
            assert!(c.starts_with("time step too large"), "{c}");
        }
        // The EPSD rolling dashpot near critical is named; below 0.75 it is not.
        for (eta, named) in [(1.0, true), (0.75, false)] {
            let mut w = world(0.5, 0.0);
            w.options.rolling_model = crate::config::RollingModel::ElasticPlasticSpringDashpot;
            w.options.rolling_damping = eta;
            let c = w.unstable_cause();
            assert_eq!(c.contains("viscous_damping"), named, "eta_r {eta}: {c}");
        }
    }
}
