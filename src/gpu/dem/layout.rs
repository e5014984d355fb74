//! The layout the shaders read: constants, status words and the Pod twins of the WGSL
//! structs in `shaders/shared/dem.wgsl` (offsets tested against naga in `tests/shaders.rs`),
//! and the encodings of walls and bodies into them. No wgpu here.

use crate::state::Wall;
use bytemuck::{Pod, Zeroable};

/// Neighbour slots per sphere. WGSL twin: `NBR_CAP` in `shaders/shared/dem.wgsl`.
/// Measured: a filling bed of 5-sphere seed clumps needs up to ~35 partners within the
/// skin (a clump's spheres overlap, so a neighbouring clump brings 3-4 of them).
pub const NBR_CAP: u32 = 56;
// `dem_forces` marks the touching partners in a 64-bit mask over the list slots.
const _: () = assert!(NBR_CAP <= 64);
/// Loaded tangential springs per sphere (pair contacts with a non-zero spring). WGSL:
/// `SPRING_CAP`. A sphere of a 5-sphere seed clump in a bed touches a few spheres of a
/// few clumps (1-3 measured on average); overflow is flagged per world, never dropped.
pub const SPRING_CAP: u32 = 24;
/// Wall-face history slots per sphere (a box takes 6, a plane or cylinder 1). WGSL: `WALL_SLOTS`.
pub const WALL_SLOTS: u32 = 8;
/// Walls per world. WGSL: `MAX_WALLS`.
pub const MAX_WALLS: usize = 4;
/// Sphere slots per hash bucket. WGSL: `CELL_CAP`. A cell (edge 2 r_max + skin) of a
/// seed bed holds about 7 spheres (the clumps' spheres overlap); overflow is flagged per
/// world with the occupancy seen, never dropped.
pub const CELL_CAP: u32 = 32;
/// Steps encoded per queue submission (the submit costs ~130 us on lavapipe).
pub const STEPS_PER_SUBMIT: u32 = 100;
/// Storage buffers one stage binds (the pipeline's single bind group: every entry of
/// `BINDINGS` but the uniform `params`).
pub const STORAGE_BUFFERS: u32 = 23;
/// An invocation of a per-sphere or per-clump stage with no slot (beyond the live lists).
/// WGSL twin: `NO_SLOT`.
pub const NO_SLOT: u32 = u32::MAX;
/// Rolling laws in `WorldParams::rolling_model`. WGSL twins: `ROLLING_CDT`, `ROLLING_EPSD`
/// in `shaders/shared/contact.wgsl`.
pub const ROLLING_CDT: u32 = 0;
/// See [`ROLLING_CDT`].
pub const ROLLING_EPSD: u32 = 1;
/// Coulomb limits in `WorldParams::tangential_limit` (`contact.tangential_limit`): spring
/// plus dashpot bounded. WGSL twins: `LIMIT_SPRING_AND_DAMPING`, `LIMIT_SPRING`
/// (shaders/shared/contact.wgsl).
pub const LIMIT_SPRING_AND_DAMPING: u32 = 0;
/// See [`LIMIT_SPRING_AND_DAMPING`]: the spring alone bounded (LIGGGHTS).
pub const LIMIT_SPRING: u32 = 1;
/// Start time standing for "never" (a finite number: shader compilers may assume no inf).
pub const NEVER: f32 = 1.0e30;

/// Status words. WGSL twins: `ST_*` in `shaders/shared/dem.wgsl`.
pub mod status {
    /// Largest hash-bucket occupancy above capacity.
    pub const CELL_NEED: usize = 0;
    /// Largest neighbour count above capacity.
    pub const NBR_NEED: usize = 1;
    /// 1 + index of a bad clump.
    pub const BAD_CLUMP: usize = 2;
    /// Rebuilds done.
    pub const REBUILDS: usize = 3;
    /// 1 non-finite, 2 too fast.
    pub const BAD_KIND: usize = 4;
    /// 1 + wall slot beyond capacity.
    pub const WALL_SLOT: usize = 5;
    /// Largest loaded-spring count above capacity.
    pub const SPRING_NEED: usize = 6;
    /// Largest count of mesh springs one sphere's new contacts carried on in one step,
    /// above `MESH_CLAIMS`.
    pub const MESH_CLAIMS: usize = 7;
    /// Global words; then [`PER_WORLD`] per world: neighbour count needed, bad-state
    /// kind, loaded springs needed.
    pub const WORDS: usize = 8;
    /// Status words per world.
    pub const PER_WORLD: usize = 3;
}

/// Global parameters of a batch. WGSL twin: `SimParams` in `shaders/shared/dem.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct SimParams {
    /// Sphere slots over all worlds.
    pub n_spheres: u32,
    /// Clump slots over all worlds.
    pub n_clumps: u32,
    /// Worlds.
    pub n_worlds: u32,
    /// Hash buckets over all worlds.
    pub n_buckets: u32,
    /// Entries of `live_spheres`: the invocations of the per-sphere stages.
    pub n_live_spheres: u32,
    /// Dispatch grid over the sphere slots in use (workgroups along x; set at each upload).
    pub sphere_gx: u32,
    /// ... along y.
    pub sphere_gy: u32,
    /// Dispatch grid over the clump slots in use, x.
    pub clump_gx: u32,
    /// ... y.
    pub clump_gy: u32,
    /// Dispatch grid over hash buckets, x.
    pub bucket_gx: u32,
    /// ... y.
    pub bucket_gy: u32,
    /// Entries of `live_clumps`: the invocations of the per-clump stages.
    pub n_live_clumps: u32,
    /// Cell edge, m (>= largest sphere diameter + skin).
    pub cell_size: f32,
    /// Verlet skin, m.
    pub skin: f32,
    /// Where the rolling springs (EPSD) start in each spring table, in vec4 entries: the
    /// tables hold `n_spheres * SPRING_CAP` tangential springs (partner id in w) and, when
    /// some world uses EPSD, as many rolling springs after them at the same index plus this
    /// offset. 0 when no world uses EPSD (the tables then hold no rolling half).
    pub roll_springs: u32,
    /// The same for the wall history, in f32 entries of `wall_hist`.
    pub roll_walls: u32,
}

/// A wall in the shader's encoding. WGSL twin: `Wall`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq, Default)]
pub struct GpuWall {
    /// See `shaders/shared/dem.wgsl`.
    pub a: [f32; 4],
    /// See `shaders/shared/dem.wgsl`.
    pub b: [f32; 4],
    /// See `shaders/shared/dem.wgsl`.
    pub c: [f32; 4],
}

/// Per-world parameters. WGSL twin: `WorldParams`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct WorldParams {
    /// Gravity, m/s^2.
    pub gravity: [f32; 3],
    /// Time step, s.
    pub dt: f32,
    /// World time at the start of the submission batch, s.
    pub t0: f32,
    /// 0: masked (WGSL `enabled`; `active` is reserved there).
    pub enabled: u32,
    /// Walls used.
    pub n_walls: u32,
    /// 0 contact distance, 1 effective radius.
    pub rolling_radius: u32,
    /// Clamp attractive normal forces.
    pub clamp_attractive: u32,
    /// This world's first hash bucket.
    pub table_base: u32,
    /// Its bucket count - 1 (a power of two).
    pub table_mask: u32,
    /// 1: the rolling torque keeps its normal (torsion) part (EDEM); 0: removed (LIGGGHTS).
    pub rolling_torsion: u32,
    /// Rolling law: [`ROLLING_CDT`] or [`ROLLING_EPSD`].
    pub rolling_model: u32,
    /// Coulomb limit: [`LIMIT_SPRING_AND_DAMPING`] or [`LIMIT_SPRING`].
    pub tangential_limit: u32,
    /// Word offset of this world's first mesh header in `mesh_data` (see `gpu::dem::mesh`).
    pub mesh_base: u32,
    /// Its mesh walls.
    pub n_meshes: u32,
    /// Seed-seed (E* Pa, G* Pa, beta, mu_s).
    pub seed_seed: [f32; 4],
    /// Seed-seed (mu_r, cohesion energy density k in J/m^3, the world's EPSD rolling
    /// dashpot ratio eta_r, 0).
    pub seed_seed_r: [f32; 4],
    /// Seed-wall (E* Pa, G* Pa, beta, mu_s).
    pub seed_wall: [f32; 4],
    /// Seed-wall (mu_r, cohesion energy density k in J/m^3, eta_r as in `seed_seed_r`, 0).
    pub seed_wall_r: [f32; 4],
    /// Walls.
    pub walls: [GpuWall; MAX_WALLS],
}

/// A clump's state. WGSL twin: `Clump`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct GpuClump {
    /// Centre of mass xyz (m), mass w (kg).
    pub pos: [f32; 4],
    /// Velocity, m/s.
    pub vel: [f32; 4],
    /// Orientation (x, y, z, w).
    pub q: [f32; 4],
    /// Body-frame angular velocity, rad/s.
    pub w_body: [f32; 4],
    /// Principal inertia, kg m^2.
    pub inertia: [f32; 4],
    /// World-frame angular velocity (derived on the GPU), rad/s.
    pub w_world: [f32; 4],
}

/// The shader encoding of a wall list; history slots assigned in order.
pub(super) fn encode_walls(walls: &[Wall]) -> Result<([GpuWall; MAX_WALLS], u32), String> {
    if walls.len() > MAX_WALLS {
        return Err(format!(
            "{} walls in one world; the GPU pipeline takes at most {MAX_WALLS}",
            walls.len()
        ));
    }
    let mut out = [GpuWall::default(); MAX_WALLS];
    let mut slot = 0u32;
    for (k, w) in walls.iter().enumerate() {
        let g = match *w {
            Wall::Plane { point, normal } => GpuWall {
                a: [point.x, point.y, point.z, 1.0],
                b: [normal.x, normal.y, normal.z, slot as f32],
                c: [0.0; 4],
            },
            Wall::Cylinder {
                axis,
                z0,
                height,
                inner_radius,
                thickness,
                velocity,
                start_time,
            } => GpuWall {
                a: [axis[0], axis[1], z0, 2.0],
                b: [height, inner_radius, thickness, slot as f32],
                c: [
                    velocity.x,
                    velocity.y,
                    velocity.z,
                    if start_time.is_finite() {
                        start_time
                    } else {
                        NEVER
                    },
                ],
            },
            Wall::Box { lo, hi } => GpuWall {
                a: [lo.x, lo.y, lo.z, 3.0],
                b: [hi.x, hi.y, hi.z, slot as f32],
                c: [0.0; 4],
            },
        };
        out[k] = g;
        slot += w.faces() as u32;
    }
    if slot > WALL_SLOTS {
        return Err(format!(
            "the walls need {slot} history slots per sphere; the GPU pipeline has {WALL_SLOTS}"
        ));
    }
    Ok((out, walls.len() as u32))
}

/// A mirror body in the shader's encoding (`w_world` is derived on the GPU: zero here).
pub(super) fn gpu_clump(b: &crate::state::Body) -> GpuClump {
    GpuClump {
        pos: [b.pos.x, b.pos.y, b.pos.z, b.mass],
        vel: [b.vel.x, b.vel.y, b.vel.z, 0.0],
        q: b.q.to_array(),
        w_body: [b.w_body.x, b.w_body.y, b.w_body.z, 0.0],
        inertia: [b.inertia.x, b.inertia.y, b.inertia.z, 0.0],
        w_world: [0.0; 4],
    }
}
