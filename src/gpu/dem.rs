//! GPU runner of the DEM step pipeline (`shaders/dem_*.wgsl`): a batch of independent
//! worlds in one set of storage buffers, advanced by the same dispatches.
//!
//! One step is this list of named dispatches (recorded once per step, many steps per
//! submission, no readback in between):
//!
//! | stage | over | does |
//! |---|---|---|
//! | `dem_tick` | worlds | step counters; each world's rebuild request into its "rebuilds now" flag; indirect sizes |
//! | `dem_bin` | spheres (indirect) | spheres of rebuilding worlds into their world's hash buckets |
//! | `dem_sort_cells` | hash buckets (indirect) | each occupied bucket into ascending sphere id (deterministic lists) |
//! | `dem_neighbors` | clumps (indirect) | per clump, one bucket search for all its spheres: lists within the skin, in cell order |
//! | `dem_forces` | spheres | Hertz-Mindlin + Coulomb + rolling torque per sphere, pairs and walls; empties the buckets after a rebuild |
//! | `dem_integrate` | clumps | reduce sphere loads to the clump, integrate, place spheres, skin test |
//!
//! The neighbour-list stages run only on the steps after some sphere of a world moved
//! more than half the skin, and only for that world (a Verlet list: contacts are re-tested
//! for real overlap every step). Springs are keyed by partner id, so a rebuild carries
//! nothing over.
//!
//! Each world has its own time step, time, walls, gravity and material pairs; its clumps
//! and spheres occupy a fixed range of slots (capacity reserved up front, e.g. for every
//! seed a particle factory will insert). Worlds never interact: each has its own hash
//! table, and lists hold only spheres binned in it. A finished world is masked (`active = 0`) and costs one
//! early return per slot.
//!
//! The host keeps a mirror [`World`] per world (the CPU reference's own state type): it is
//! refreshed after every [`DemBatch::advance`], and whatever the host changed in it
//! (inserted bodies, moved or removed walls) is uploaded before the next one. The mirror
//! is also what the measurement and particle-factory code read, so the CPU reference and
//! the GPU path share every line above the step.

use super::context::GpuContext;
use super::stage_timer::StageTimer;
use crate::config::RollingRadius;
use crate::cpu::dem::{SimError, Wall, World};
use bytemuck::{Pod, Zeroable};
use glam::{Quat, Vec3};

/// Neighbour slots per sphere. WGSL twin: `NBR_CAP` in `shaders/shared/dem.wgsl`.
/// Measured: a filling bed of 5-sphere seed clumps needs up to ~35 partners within the
/// skin (a clump's spheres overlap, so a neighbouring clump brings 3-4 of them).
pub const NBR_CAP: u32 = 56;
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
/// Storage buffers one stage binds (the pipeline's single bind group).
pub const STORAGE_BUFFERS: u32 = 20;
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
    /// Padding.
    pub _pad3: u32,
    /// Dispatch grid over spheres (workgroups along x).
    pub sphere_gx: u32,
    /// ... along y.
    pub sphere_gy: u32,
    /// Dispatch grid over clumps, x.
    pub clump_gx: u32,
    /// ... y.
    pub clump_gy: u32,
    /// Dispatch grid over hash buckets, x.
    pub bucket_gx: u32,
    /// ... y.
    pub bucket_gy: u32,
    /// Padding.
    pub _pad0: u32,
    /// Cell edge, m (>= largest sphere diameter + skin).
    pub cell_size: f32,
    /// Verlet skin, m.
    pub skin: f32,
    /// Padding.
    pub _pad1: [f32; 2],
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
    /// Seed-seed (E* Pa, G* Pa, beta, mu_s).
    pub seed_seed: [f32; 4],
    /// Seed-seed (mu_r, cohesion energy density k in J/m^3, 0, 0).
    pub seed_seed_r: [f32; 4],
    /// Seed-wall (E* Pa, G* Pa, beta, mu_s).
    pub seed_wall: [f32; 4],
    /// Seed-wall (mu_r, 0, 0, 0).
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

/// Why a batch cannot be built or advanced.
#[derive(Debug, thiserror::Error)]
pub enum DemError {
    /// The adapter cannot hold or run the batch.
    #[error("{what}: needs {needed}, the adapter allows {allowed}")]
    Limit {
        /// Which buffer or limit.
        what: String,
        /// Needed.
        needed: u64,
        /// Allowed.
        allowed: u64,
    },
    /// A fixed-capacity buffer overflowed.
    #[error("buffer {buffer} overflowed: capacity {capacity}, needed at least {needed}{hint}")]
    Overflow {
        /// Buffer name.
        buffer: &'static str,
        /// Its capacity.
        capacity: u64,
        /// What would have fitted.
        needed: u64,
        /// What to do.
        hint: &'static str,
    },
    /// A world's state blew up.
    #[error("world {world}: {source}")]
    Unstable {
        /// World index in the batch.
        world: usize,
        /// What happened.
        source: SimError,
    },
}

/// Slots reserved for one world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Capacity {
    /// Clumps.
    pub clumps: usize,
    /// Spheres.
    pub spheres: usize,
}

/// The compiled pipelines, apart from any simulation state (one set per device).
pub struct DemPipelines {
    layout0: wgpu::BindGroupLayout,
    layout1: wgpu::BindGroupLayout,
    tick: wgpu::ComputePipeline,
    bin: wgpu::ComputePipeline,
    sort_cells: wgpu::ComputePipeline,
    neighbors: wgpu::ComputePipeline,
    forces: wgpu::ComputePipeline,
    integrate: wgpu::ComputePipeline,
    pose: wgpu::ComputePipeline,
}

/// Stages of a step, in dispatch order (names of their WGSL files).
pub const STEP_STAGES: [&str; 6] = [
    "dem_tick",
    "dem_bin",
    "dem_sort_cells",
    "dem_neighbors",
    "dem_forces",
    "dem_integrate",
];

impl DemPipelines {
    /// Compile every stage.
    pub fn new(ctx: &GpuContext) -> Result<DemPipelines, DemError> {
        let has = ctx.limits.max_storage_buffers_per_shader_stage;
        if has < STORAGE_BUFFERS {
            return Err(DemError::Limit {
                what: "max_storage_buffers_per_shader_stage".into(),
                needed: u64::from(STORAGE_BUFFERS),
                allowed: u64::from(has),
            });
        }
        let device = &ctx.device;
        let storage = |binding| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only: false },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
        entries.extend((1..=STORAGE_BUFFERS).map(storage));
        let layout0 = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("dem.state"),
            entries: &entries,
        });
        let layout1 = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("dem.indirect"),
            entries: &[storage(0)],
        });
        let pl0 = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("dem"),
            bind_group_layouts: &[Some(&layout0)],
            immediate_size: 0,
        });
        let pl1 = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("dem_tick"),
            bind_group_layouts: &[Some(&layout0), Some(&layout1)],
            immediate_size: 0,
        });
        let make = |stage: &str, entry: &str, layout: &wgpu::PipelineLayout| {
            super::shaders::compute_pipeline(device, stage, entry, Some(layout))
        };
        Ok(DemPipelines {
            tick: make("dem_tick", "main", &pl1),
            bin: make("dem_bin", "main", &pl0),
            sort_cells: make("dem_sort_cells", "main", &pl0),
            neighbors: make("dem_neighbors", "main", &pl0),
            forces: make("dem_forces", "main", &pl0),
            integrate: make("dem_integrate", "main", &pl0),
            pose: make("dem_integrate", "pose", &pl0),
            layout0,
            layout1,
        })
    }
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    clump_base: usize,
    cap: Capacity,
    sphere_base: usize,
    /// The world's hash table: first bucket, bucket count - 1.
    table_base: u32,
    table_mask: u32,
    /// Bodies whose static data (info, sphere offsets) is on the GPU.
    uploaded: usize,
    uploaded_spheres: usize,
}

struct Buffers {
    params: wgpu::Buffer,
    worlds: wgpu::Buffer,
    world_steps: wgpu::Buffer,
    status: wgpu::Buffer,
    clumps: wgpu::Buffer,
    clump_info: wgpu::Buffer,
    sphere_local: wgpu::Buffer,
    sphere_info: wgpu::Buffer,
    sphere_state: wgpu::Buffer,
    sphere_load: wgpu::Buffer,
    ref_pos: wgpu::Buffer,
    nbr: wgpu::Buffer,
    nbr_count: wgpu::Buffer,
    /// The two spring tables; `DemBatch::cur` says which holds the current springs.
    springs: [wgpu::Buffer; 2],
    wall_hist: wgpu::Buffer,
    cell_count: wgpu::Buffer,
    cell_slots: wgpu::Buffer,
    world_flags: wgpu::Buffer,
    sphere_cell: wgpu::Buffer,
    sphere_aux: wgpu::Buffer,
    indirect: wgpu::Buffer,
}

/// Per-body loads of the last step, read back for parity checks.
#[derive(Debug, Clone, Default)]
pub struct Loads {
    /// Force on each body including gravity (world frame), N.
    pub forces: Vec<Vec3>,
    /// Torque on each body about its centre of mass (world frame), N m.
    pub torques: Vec<Vec3>,
    /// Contacts (each pair once, plus wall contacts).
    pub contacts: usize,
}

/// Where a batch's wall time went, summed over its [`DemBatch::advance`] calls, s.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct BatchProfile {
    /// Host to GPU: what changed in the mirrors (new bodies, walls, per-world words).
    pub upload_s: f64,
    /// The steps themselves: recording, submitting and waiting for the queue to drain.
    pub steps_s: f64,
    /// GPU to host: status words and clump states into the mirrors.
    pub readback_s: f64,
    /// The whole batch job from its start to its end (set by `run_batch`; includes the
    /// host logic of every run between chunks).
    pub total_s: f64,
    /// Steps (set by `run_batch`).
    pub steps: u64,
    /// World neighbour-list rebuilds (set by `run_batch`).
    pub rebuilds: u64,
    /// Mean GPU time per step of each stage, ms, from timestamp queries of sampled steps
    /// (set by `run_batch` when asked; empty otherwise or without timestamp queries).
    pub stage_ms: Vec<(String, f64)>,
    /// Steps those means are over.
    pub stage_samples: u64,
}

/// A neighbour-list stage: (name, pipeline, indirect size offset in bytes, direct grid).
type RebuildStage<'p> = (&'static str, &'p wgpu::ComputePipeline, u64, (u32, u32));

/// K worlds on the GPU. See the module docs.
pub struct DemBatch<'a> {
    ctx: &'a GpuContext,
    pipes: &'a DemPipelines,
    /// Host mirrors, one per world (valid after each `advance`).
    pub worlds: Vec<World>,
    /// Worlds still stepped (false: masked).
    pub active: Vec<bool>,
    slots: Vec<Slot>,
    params: SimParams,
    bufs: Buffers,
    /// State bind groups: `bg0[c]` reads springs from table c and writes table 1 - c.
    bg0: [wgpu::BindGroup; 2],
    bg1: wgpu::BindGroup,
    /// Which spring table holds the springs of the last step.
    cur: usize,
    max_radius: f32,
    /// Neighbour-list rebuilds so far.
    pub rebuilds: u64,
    /// Steps so far.
    pub steps: u64,
    /// Worlds that failed at the last pull, with why (all of them; `pull` returns the first).
    pub failed: Vec<(usize, SimError)>,
    /// Where the time went.
    pub profile: BatchProfile,
    /// Per world: the clump states the GPU holds as of the last upload or readback, to
    /// upload only what the host changed since.
    synced: Vec<Vec<GpuClump>>,
    /// Clump states were uploaded: the spheres must be placed from them before stepping.
    needs_pose: bool,
    /// Per-stage timestamps of sampled steps (off unless asked for).
    timer: Option<StageTimer>,
}

fn grid(ctx: &GpuContext, n: usize) -> (u32, u32) {
    ctx.dispatch_grid(n.max(1) as u32)
}

/// The shader encoding of a wall list; history slots assigned in order.
fn encode_walls(walls: &[Wall]) -> Result<([GpuWall; MAX_WALLS], u32), String> {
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

fn world_params(w: &World, active: bool, slot: &Slot) -> Result<WorldParams, String> {
    let (walls, n_walls) = encode_walls(&w.walls)?;
    let pair = |p: &crate::physics::contact::PairParams| [p.e_star, p.g_star, p.beta, p.mu_s];
    Ok(WorldParams {
        gravity: w.gravity.to_array(),
        dt: w.dt,
        t0: w.time as f32,
        enabled: u32::from(active),
        n_walls,
        rolling_radius: match w.options.rolling_radius {
            RollingRadius::ContactDistance => 0,
            RollingRadius::EffectiveRadius => 1,
        },
        clamp_attractive: u32::from(w.options.clamp_attractive),
        table_base: slot.table_base,
        table_mask: slot.table_mask,
        rolling_torsion: u32::from(w.options.rolling_torsion),
        seed_seed: pair(&w.seed_seed),
        seed_seed_r: [w.seed_seed.mu_r, w.seed_seed.cohesion, 0.0, 0.0],
        seed_wall: pair(&w.seed_wall),
        seed_wall_r: [w.seed_wall.mu_r, 0.0, 0.0, 0.0],
        walls,
    })
}

/// A mirror body in the shader's encoding (`w_world` is derived on the GPU: zero here).
fn gpu_clump(b: &crate::cpu::dem::Body) -> GpuClump {
    GpuClump {
        pos: [b.pos.x, b.pos.y, b.pos.z, b.mass],
        vel: [b.vel.x, b.vel.y, b.vel.z, 0.0],
        q: b.q.to_array(),
        w_body: [b.w_body.x, b.w_body.y, b.w_body.z, 0.0],
        inertia: [b.inertia.x, b.inertia.y, b.inertia.z, 0.0],
        w_world: [0.0; 4],
    }
}

/// Largest sphere radius in a world, m.
pub fn max_radius(w: &World) -> f32 {
    w.templates
        .iter()
        .flat_map(|t| t.elements.iter().map(|e| e.radius))
        .fold(0.0f32, f32::max)
}

impl<'a> DemBatch<'a> {
    /// Allocate the buffers for `worlds` with the capacities given (at least their current
    /// bodies) and upload them. `max_radius` bounds every sphere that will ever be added
    /// (m; sizes the grid cells); `skin` is the Verlet margin (m).
    pub fn new(
        ctx: &'a GpuContext,
        pipes: &'a DemPipelines,
        worlds: Vec<World>,
        caps: &[Capacity],
        max_radius: f32,
        skin: f32,
    ) -> Result<DemBatch<'a>, DemError> {
        assert_eq!(worlds.len(), caps.len());
        let mut slots = Vec::with_capacity(worlds.len());
        let (mut nc, mut ns, mut nb) = (0usize, 0usize, 0usize);
        for (w, cap) in worlds.iter().zip(caps) {
            let cap = Capacity {
                clumps: cap.clumps.max(w.bodies.len()).max(1),
                spheres: cap.spheres.max(w.sphere_count()).max(1),
            };
            // Two buckets per sphere slot: cells hold several spheres, so most buckets
            // stay empty and few cells share one.
            let table = (2 * cap.spheres).next_power_of_two().max(64);
            slots.push(Slot {
                clump_base: nc,
                cap,
                sphere_base: ns,
                table_base: nb as u32,
                table_mask: (table - 1) as u32,
                uploaded: 0,
                uploaded_spheres: 0,
            });
            nc += cap.clumps;
            ns += cap.spheres;
            nb += table;
        }
        let (sgx, sgy) = grid(ctx, ns);
        let (cgx, cgy) = grid(ctx, nc);
        let (bgx, bgy) = grid(ctx, nb);
        let params = SimParams {
            n_spheres: ns as u32,
            n_clumps: nc as u32,
            n_worlds: worlds.len() as u32,
            n_buckets: nb as u32,
            _pad3: 0,
            sphere_gx: sgx,
            sphere_gy: sgy,
            clump_gx: cgx,
            clump_gy: cgy,
            bucket_gx: bgx,
            bucket_gy: bgy,
            _pad0: 0,
            cell_size: 2.0 * max_radius + skin,
            skin,
            _pad1: [0.0; 2],
        };
        let limit = ctx
            .limits
            .max_storage_buffer_binding_size
            .min(ctx.limits.max_buffer_size);
        let device = &ctx.device;
        let make = |label: &'static str, bytes: usize| -> Result<wgpu::Buffer, DemError> {
            let size = (bytes.max(16) as u64).next_multiple_of(16);
            if size > limit {
                return Err(DemError::Limit {
                    what: format!("storage buffer {label} (bytes)"),
                    needed: size,
                    allowed: limit,
                });
            }
            Ok(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::COPY_DST
                    | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            }))
        };
        let cap = NBR_CAP as usize;
        let bufs = Buffers {
            params: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("params"),
                size: std::mem::size_of::<SimParams>() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            worlds: make("worlds", worlds.len() * std::mem::size_of::<WorldParams>())?,
            world_steps: make("world_steps", worlds.len() * 4)?,
            status: make(
                "status",
                (status::WORDS + status::PER_WORLD * worlds.len()) * 4,
            )?,
            clumps: make("clumps", nc * std::mem::size_of::<GpuClump>())?,
            clump_info: make("clump_info", nc * 16)?,
            sphere_local: make("sphere_local", ns * 16)?,
            sphere_info: make("sphere_info", ns * 16)?,
            sphere_state: make("sphere_state", ns * 32)?,
            sphere_load: make("sphere_load", ns * 32)?,
            ref_pos: make("ref_pos", ns * 16)?,
            nbr: make("nbr", ns * cap * 4)?,
            nbr_count: make("nbr_count", ns * 4)?,
            springs: [
                make("springs", ns * SPRING_CAP as usize * 16)?,
                make("springs", ns * SPRING_CAP as usize * 16)?,
            ],
            wall_hist: make("wall_hist", ns * WALL_SLOTS as usize * 12)?,
            cell_count: make("cell_count", nb * 4)?,
            cell_slots: make("cell_slots", nb * CELL_CAP as usize * 4)?,
            world_flags: make("world_flags", worlds.len() * 8)?,
            sphere_cell: make("sphere_cell", ns * 4)?,
            sphere_aux: make("sphere_aux", ns * 16)?,
            indirect: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("indirect"),
                size: 48,
                usage: wgpu::BufferUsages::STORAGE
                    | wgpu::BufferUsages::INDIRECT
                    | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        };
        ctx.queue
            .write_buffer(&bufs.params, 0, bytemuck::bytes_of(&params));
        let b = &bufs;
        let state_group = |c: usize| {
            let order = [
                &b.params,
                &b.worlds,
                &b.world_steps,
                &b.status,
                &b.clumps,
                &b.clump_info,
                &b.sphere_local,
                &b.sphere_info,
                &b.sphere_state,
                &b.sphere_load,
                &b.ref_pos,
                &b.nbr,
                &b.nbr_count,
                &b.springs[c],
                &b.wall_hist,
                &b.cell_count,
                &b.cell_slots,
                &b.springs[1 - c],
                &b.world_flags,
                &b.sphere_cell,
                &b.sphere_aux,
            ];
            let entries: Vec<wgpu::BindGroupEntry> = order
                .iter()
                .enumerate()
                .map(|(i, buf)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: buf.as_entire_binding(),
                })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("dem.state"),
                layout: &pipes.layout0,
                entries: &entries,
            })
        };
        let bg0 = [state_group(0), state_group(1)];
        let bg1 = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("dem.indirect"),
            layout: &pipes.layout1,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: bufs.indirect.as_entire_binding(),
            }],
        });
        let n = worlds.len();
        Ok(DemBatch {
            ctx,
            pipes,
            worlds,
            active: vec![true; n],
            slots,
            params,
            bufs,
            bg0,
            bg1,
            cur: 0,
            max_radius,
            rebuilds: 0,
            steps: 0,
            failed: Vec::new(),
            profile: BatchProfile::default(),
            synced: vec![Vec::new(); n],
            needs_pose: true,
            timer: None,
        })
    }

    /// Spheres over all worlds (slots).
    pub fn sphere_slots(&self) -> usize {
        self.params.n_spheres as usize
    }

    /// The batch's parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Upload what the host changed in the mirrors: new or changed bodies (which request a
    /// neighbour-list rebuild and a placement of the spheres), and every world's
    /// parameters, time and walls (a few hundred bytes per world).
    pub fn push(&mut self) -> Result<(), DemError> {
        let q = &self.ctx.queue;
        let mut wp = Vec::with_capacity(self.worlds.len());
        let mut any_changed = false;
        for (wi, w) in self.worlds.iter().enumerate() {
            let mut changed = false;
            let slot = &mut self.slots[wi];
            if w.bodies.len() > slot.cap.clumps {
                return Err(DemError::Overflow {
                    buffer: "clumps",
                    capacity: slot.cap.clumps as u64,
                    needed: w.bodies.len() as u64,
                    hint: " (world capacity reserved at batch creation)",
                });
            }
            let ns = w.sphere_count();
            if ns > slot.cap.spheres {
                return Err(DemError::Overflow {
                    buffer: "spheres",
                    capacity: slot.cap.spheres as u64,
                    needed: ns as u64,
                    hint: " (world capacity reserved at batch creation)",
                });
            }
            if slot.uploaded > w.bodies.len() {
                // Bodies were removed: re-send everything of this world.
                slot.uploaded = 0;
                slot.uploaded_spheres = 0;
            }
            if slot.uploaded < w.bodies.len() {
                let first = slot.uploaded;
                let mut info = Vec::new();
                let mut local = Vec::new();
                let mut sinfo = Vec::new();
                let s0 = w.bodies[first].first_sphere as usize;
                for (bi, b) in w.bodies.iter().enumerate().skip(first) {
                    let t = &w.templates[b.template as usize];
                    info.push([
                        wi as u32,
                        (slot.sphere_base + b.first_sphere as usize) as u32,
                        t.elements.len() as u32,
                        1,
                    ]);
                    for e in &t.elements {
                        if e.radius > self.max_radius * 1.0001 {
                            return Err(DemError::Limit {
                                what: format!(
                                    "sphere radius of world {wi} body {bi} (um; the batch's grid was sized for the largest radius given)"
                                ),
                                needed: (e.radius * 1e6) as u64,
                                allowed: (self.max_radius * 1e6) as u64,
                            });
                        }
                        local.push([e.offset[0], e.offset[1], e.offset[2], e.radius]);
                        sinfo.push([(slot.clump_base + bi) as u32, wi as u32, 1, 0]);
                    }
                }
                q.write_buffer(
                    &self.bufs.clump_info,
                    ((slot.clump_base + first) * 16) as u64,
                    bytemuck::cast_slice(&info),
                );
                q.write_buffer(
                    &self.bufs.sphere_local,
                    ((slot.sphere_base + s0) * 16) as u64,
                    bytemuck::cast_slice(&local),
                );
                q.write_buffer(
                    &self.bufs.sphere_info,
                    ((slot.sphere_base + s0) * 16) as u64,
                    bytemuck::cast_slice(&sinfo),
                );
                slot.uploaded = w.bodies.len();
                slot.uploaded_spheres = ns;
            }
            let clumps: Vec<GpuClump> = w.bodies.iter().map(gpu_clump).collect();
            // Only the clumps the host changed (or added) since the GPU last had them:
            // from the first one that differs on.
            let synced = &self.synced[wi];
            let first = clumps
                .iter()
                .zip(synced.iter())
                .position(|(a, b)| a != b)
                .unwrap_or(synced.len().min(clumps.len()));
            if first < clumps.len() || clumps.len() != synced.len() {
                changed = true;
            }
            if first < clumps.len() {
                q.write_buffer(
                    &self.bufs.clumps,
                    ((slot.clump_base + first) * std::mem::size_of::<GpuClump>()) as u64,
                    bytemuck::cast_slice(&clumps[first..]),
                );
            }
            self.synced[wi] = clumps;
            if changed {
                // Ask this world for a rebuild. Only the request word is written: one the
                // last step raised on the GPU (skin test) stays raised.
                q.write_buffer(
                    &self.bufs.world_flags,
                    (8 * wi) as u64,
                    bytemuck::bytes_of(&1u32),
                );
            }
            any_changed |= changed;
            wp.push(
                world_params(w, self.active[wi], slot).map_err(|e| DemError::Limit {
                    what: format!("world {wi}: {e}"),
                    needed: 0,
                    allowed: 0,
                })?,
            );
        }
        q.write_buffer(&self.bufs.worlds, 0, bytemuck::cast_slice(&wp));
        q.write_buffer(
            &self.bufs.world_steps,
            0,
            bytemuck::cast_slice(&vec![0u32; self.worlds.len()]),
        );
        let st = vec![0u32; status::WORDS + status::PER_WORLD * self.worlds.len()];
        q.write_buffer(&self.bufs.status, 0, bytemuck::cast_slice(&st));
        if any_changed {
            self.needs_pose = true;
        }
        Ok(())
    }

    fn dispatch(&self, pass: &mut wgpu::ComputePass, p: &wgpu::ComputePipeline, g: (u32, u32)) {
        pass.set_pipeline(p);
        pass.dispatch_workgroups(g.0, g.1, 1);
    }

    /// The neighbour-list stages in dispatch order: (name, pipeline, byte offset of its
    /// indirect size written by `dem_tick`, direct grid).
    fn rebuild_stages(&self) -> [RebuildStage<'_>; 3] {
        let p = &self.params;
        let pp = self.pipes;
        [
            ("dem_bin", &pp.bin, 0, (p.sphere_gx, p.sphere_gy)),
            (
                "dem_sort_cells",
                &pp.sort_cells,
                24,
                (p.bucket_gx, p.bucket_gy),
            ),
            ("dem_neighbors", &pp.neighbors, 12, (p.clump_gx, p.clump_gy)),
        ]
    }

    /// The dispatches of one step in order ([`STEP_STAGES`]): (pipeline, byte offset of the
    /// indirect size written by `dem_tick`, or None and the direct grid).
    fn step_dispatches(&self) -> Vec<(&wgpu::ComputePipeline, Option<u64>, (u32, u32))> {
        let p = &self.params;
        let pp = self.pipes;
        let mut out = vec![(&pp.tick, None, (1, 1))];
        for (_, pipe, offset, g) in self.rebuild_stages() {
            out.push((pipe, Some(offset), g));
        }
        out.push((&pp.forces, None, (p.sphere_gx, p.sphere_gy)));
        out.push((&pp.integrate, None, (p.clump_gx, p.clump_gy)));
        out
    }

    fn record_dispatch(
        &self,
        pass: &mut wgpu::ComputePass,
        d: (&wgpu::ComputePipeline, Option<u64>, (u32, u32)),
    ) {
        match d {
            (pipe, Some(offset), _) => {
                pass.set_pipeline(pipe);
                pass.dispatch_workgroups_indirect(&self.bufs.indirect, offset);
            }
            (pipe, None, g) => self.dispatch(pass, pipe, g),
        }
    }

    /// Record one step; the neighbour-list stages take the indirect sizes of `dem_tick`.
    fn record_step(&mut self, pass: &mut wgpu::ComputePass) {
        // Springs are read from table `cur` and written to the other: swap after the step.
        pass.set_bind_group(0, &self.bg0[self.cur], &[]);
        pass.set_bind_group(1, &self.bg1, &[]);
        for d in self.step_dispatches() {
            self.record_dispatch(pass, d);
        }
        self.cur = 1 - self.cur;
    }

    /// Record one step as one timed pass per stage (see [`StageTimer`]).
    fn record_timed_step(&mut self, enc: &mut wgpu::CommandEncoder) {
        let Some(timer) = self.timer.as_ref() else {
            return;
        };
        for (k, d) in self.step_dispatches().into_iter().enumerate() {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(STEP_STAGES[k]),
                timestamp_writes: Some(timer.writes(k)),
            });
            pass.set_bind_group(0, &self.bg0[self.cur], &[]);
            pass.set_bind_group(1, &self.bg1, &[]);
            self.record_dispatch(&mut pass, d);
        }
        self.cur = 1 - self.cur;
    }

    /// Time the stages of one sampled step per submission from now on (timestamp
    /// queries); false when the device has none. See [`StageTimer`].
    pub fn time_stages(&mut self) -> bool {
        if self.timer.is_none() {
            self.timer = StageTimer::new(self.ctx, &STEP_STAGES);
        }
        self.timer.is_some()
    }

    /// Mean GPU time per step of each stage over the sampled steps, ms (empty unless
    /// [`time_stages`](Self::time_stages) was called and a step was sampled), and the
    /// number of steps sampled.
    pub fn stage_times(&self) -> (Vec<(String, f64)>, u64) {
        self.timer
            .as_ref()
            .map(|t| (t.mean_ms(), t.samples()))
            .unwrap_or_default()
    }

    /// Run `steps` steps on the GPU without any readback (call [`push`](Self::push) first
    /// when the mirrors changed).
    pub fn run(&mut self, steps: u32) {
        let mut left = steps;
        let mut first = true;
        while left > 0 {
            let n = left.min(STEPS_PER_SUBMIT);
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("dem.steps"),
                });
            let sample = self.timer.as_mut().and_then(|t| t.pick(n));
            let before = sample.unwrap_or(n);
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("dem.step"),
                    timestamp_writes: None,
                });
                if first && self.needs_pose {
                    pass.set_bind_group(0, &self.bg0[self.cur], &[]);
                    self.dispatch(
                        &mut pass,
                        &self.pipes.pose,
                        (self.params.clump_gx, self.params.clump_gy),
                    );
                    first = false;
                }
                for _ in 0..before {
                    self.record_step(&mut pass);
                }
            }
            if sample.is_some() {
                self.record_timed_step(&mut enc);
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("dem.step"),
                    timestamp_writes: None,
                });
                for _ in before + 1..n {
                    self.record_step(&mut pass);
                }
                drop(pass);
                if let Some(t) = self.timer.as_mut() {
                    t.resolve(&mut enc);
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            self.needs_pose = false;
            left -= n;
        }
        self.steps += u64::from(steps);
    }

    /// Wait until the GPU has finished everything submitted.
    pub fn finish(&self) {
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .expect("device lost");
    }

    /// Read the status words (global ones, then two per world).
    pub fn read_status(&self) -> Vec<u32> {
        super::read_buffer::<u32>(
            self.ctx,
            &self.bufs.status,
            status::WORDS + status::PER_WORLD * self.worlds.len(),
        )
    }

    /// Read the GPU state into the mirrors (bodies, time, steps) after `steps` steps and
    /// turn the status words into errors.
    pub fn pull(&mut self, steps: u32) -> Result<(), DemError> {
        let st = self.read_status();
        self.rebuilds += u64::from(st[status::REBUILDS]);
        let clumps = super::read_buffer::<GpuClump>(
            self.ctx,
            &self.bufs.clumps,
            self.params.n_clumps as usize,
        );
        for (wi, w) in self.worlds.iter_mut().enumerate() {
            if !self.active[wi] {
                continue;
            }
            let base = self.slots[wi].clump_base;
            for (k, b) in w.bodies.iter_mut().enumerate() {
                let c = &clumps[base + k];
                b.pos = Vec3::new(c.pos[0], c.pos[1], c.pos[2]);
                b.vel = Vec3::new(c.vel[0], c.vel[1], c.vel[2]);
                b.q = Quat::from_array(c.q);
                b.w_body = Vec3::new(c.w_body[0], c.w_body[1], c.w_body[2]);
            }
            self.synced[wi] = w.bodies.iter().map(gpu_clump).collect();
            for _ in 0..steps {
                w.time += f64::from(w.dt);
            }
            w.steps += u64::from(steps);
        }
        if st[status::CELL_NEED] != 0 {
            return Err(DemError::Overflow {
                buffer: "cell_slots",
                capacity: u64::from(CELL_CAP),
                needed: u64::from(st[status::CELL_NEED]),
                hint: " (spheres per hash bucket; CELL_CAP must grow for this packing)",
            });
        }
        if st[status::WALL_SLOT] != 0 {
            return Err(DemError::Overflow {
                buffer: "wall_hist",
                capacity: u64::from(WALL_SLOTS),
                needed: u64::from(st[status::WALL_SLOT]),
                hint: " (slots per sphere; fewer walls or box faces per world)",
            });
        }
        // Per-world failures: the first world with one is reported (and should be
        // masked by the caller); every other one is reported at the next pull, since
        // its flag is set again by its next step or rebuild only if the cause persists,
        // so report all of them through `failed_worlds` too.
        self.failed.clear();
        for wi in 0..self.worlds.len() {
            let need = st[status::WORDS + status::PER_WORLD * wi];
            let bad = st[status::WORDS + status::PER_WORLD * wi + 1];
            let springs = st[status::WORDS + status::PER_WORLD * wi + 2];
            if springs != 0 {
                self.failed.push((
                    wi,
                    SimError::Engine(format!(
                        "buffer springs overflowed: capacity {SPRING_CAP} loaded tangential springs per sphere, needed at least {springs} (SPRING_CAP must grow for this scene)"
                    )),
                ));
            } else if need != 0 {
                self.failed.push((
                    wi,
                    SimError::Engine(format!(
                        "buffer nbr overflowed: capacity {NBR_CAP} partners per sphere, needed at least {need} (spheres of other clumps within r_i + r_j + skin; NBR_CAP must grow for this shape)"
                    )),
                ));
            } else if bad != 0 {
                let w = &self.worlds[wi];
                let what = if bad == 1 {
                    "has a non-finite state (NaN or inf)".to_string()
                } else {
                    format!("moves faster than {} m/s", crate::cpu::dem::MAX_SPEED)
                };
                let c = st[status::BAD_CLUMP] as usize;
                let slot = self.slots[wi];
                let body = if c > slot.clump_base && c <= slot.clump_base + slot.cap.clumps {
                    c - 1 - slot.clump_base
                } else {
                    0
                };
                self.failed.push((
                    wi,
                    SimError::Unstable {
                        step: w.steps,
                        time: w.time,
                        body,
                        what: format!("{what} (within the last {steps} steps)"),
                        cause: "time step too large for the stiffness (lower simulation.time_step_rayleigh_fraction) or bodies inserted overlapping".into(),
                    },
                ));
            }
        }
        if let Some((wi, e)) = self.failed.first() {
            return Err(DemError::Unstable {
                world: *wi,
                source: e.clone(),
            });
        }
        Ok(())
    }

    /// Upload what changed, run `steps` steps, read back into the mirrors.
    pub fn advance(&mut self, steps: u32) -> Result<(), DemError> {
        let t0 = std::time::Instant::now();
        self.push()?;
        let t1 = std::time::Instant::now();
        self.run(steps);
        self.finish();
        let t2 = std::time::Instant::now();
        if let Some(t) = self.timer.as_mut() {
            t.collect(self.ctx);
        }
        let res = self.pull(steps);
        let t3 = std::time::Instant::now();
        let p = &mut self.profile;
        p.upload_s += (t1 - t0).as_secs_f64();
        p.steps_s += (t2 - t1).as_secs_f64();
        p.readback_s += (t3 - t2).as_secs_f64();
        res
    }

    /// Per-body loads of the last step of world `wi` (sums of the sphere loads in sphere
    /// order, as `dem_integrate` does, plus gravity).
    pub fn read_loads(&self, wi: usize) -> Loads {
        let slot = self.slots[wi];
        let w = &self.worlds[wi];
        let ns = w.sphere_count();
        let raw = self.read_range::<[f32; 4]>(&self.bufs.sphere_load, slot.sphere_base * 2, ns * 2);
        let aux = self.read_range::<[u32; 4]>(&self.bufs.sphere_aux, slot.sphere_base, ns);
        let mut out = Loads::default();
        let mut pair_sides = 0usize;
        for b in &w.bodies {
            let n = w.templates[b.template as usize].elements.len();
            let (mut f, mut t) = (Vec3::ZERO, Vec3::ZERO);
            for s in b.first_sphere as usize..b.first_sphere as usize + n {
                f += Vec3::from_slice(&raw[2 * s][..3]);
                t += Vec3::from_slice(&raw[2 * s + 1][..3]);
                let bits = aux[s][3];
                pair_sides += (bits & 0xffff) as usize; // each pair counted by both spheres
                out.contacts += (bits >> 16) as usize; // walls
            }
            out.forces.push(f + w.gravity * b.mass);
            out.torques.push(t);
        }
        out.contacts += pair_sides / 2;
        out
    }

    /// Contact history of world `wi` keyed like the CPU reference's (`World::history`):
    /// (sphere a, sphere b), a < b, world-local sphere ids; walls as
    /// (sphere, WALL_KEY + wall * 8 + face). Only non-zero entries. Pairs are read from
    /// sphere a's spring table (sphere b holds the same spring).
    pub fn read_history(&self, wi: usize) -> Vec<((u32, u32), Vec3)> {
        let slot = self.slots[wi];
        let w = &self.worlds[wi];
        let ns = w.sphere_count();
        let cap = SPRING_CAP as usize;
        let sp = self.read_range::<[f32; 4]>(
            &self.bufs.springs[self.cur],
            slot.sphere_base * cap,
            ns * cap,
        );
        let aux = self.read_range::<[u32; 4]>(&self.bufs.sphere_aux, slot.sphere_base, ns);
        let ws = WALL_SLOTS as usize;
        let wh =
            self.read_range::<f32>(&self.bufs.wall_hist, slot.sphere_base * ws * 3, ns * ws * 3);
        let mut out = Vec::new();
        for i in 0..ns {
            for e in &sp[i * cap..i * cap + (aux[i][0] as usize).min(cap)] {
                let j = e[3] as usize - slot.sphere_base;
                let v = Vec3::new(e[0], e[1], e[2]);
                if i < j && v != Vec3::ZERO {
                    out.push(((i as u32, j as u32), v));
                }
            }
            let mut s0 = 0;
            for (wk, wall) in w.walls.iter().enumerate() {
                let faces = wall.faces();
                for f in 0..faces {
                    let k = (i * ws + s0 + f) * 3;
                    let v = Vec3::from_slice(&wh[k..k + 3]);
                    let loaded = (aux[i][2] >> (s0 + f)) & 1 == 1;
                    if loaded && v != Vec3::ZERO {
                        out.push((
                            (
                                i as u32,
                                crate::cpu::dem::WALL_KEY + wk as u32 * 8 + f as u32,
                            ),
                            v,
                        ));
                    }
                }
                s0 += faces;
            }
        }
        out.sort_by_key(|e| e.0);
        out
    }

    fn read_range<T: Pod>(&self, buf: &wgpu::Buffer, first: usize, count: usize) -> Vec<T> {
        super::read_buffer_at::<T>(self.ctx, buf, first, count)
    }

    /// Mean wall time of each step stage, ms per dispatch: `reps` repetitions recorded in
    /// one submission and timed with the GPU drained before and after. With every world
    /// marked as rebuilding, `dem_bin` + `dem_forces`, then with `dem_sort_cells`, then with
    /// `dem_neighbors` too are timed (each repetition a consistent rebuild: `dem_forces`
    /// empties the buckets again), and the rebuild stages are the differences from `dem_forces`
    /// timed with no world rebuilding; `dem_tick` and `dem_integrate` alone. The figure
    /// includes the per-dispatch cost (~60 us on lavapipe); the adapter's timestamp queries
    /// are not used, so it is the same kind on every adapter. Advances the state (use on
    /// benchmark worlds only).
    pub fn profile_stages(&mut self, reps: u32) -> Vec<(String, f64)> {
        let p = self.params;
        let pp = self.pipes;
        let nw = self.worlds.len();
        let set_rebuilding = |on: bool| {
            let flags: Vec<u32> = (0..2 * nw).map(|k| u32::from(on && k % 2 == 1)).collect();
            self.ctx
                .queue
                .write_buffer(&self.bufs.world_flags, 0, bytemuck::cast_slice(&flags));
        };
        let time = |seq: &[(&wgpu::ComputePipeline, (u32, u32))], with_tick: bool| -> f64 {
            self.finish();
            let t0 = std::time::Instant::now();
            let mut enc = self
                .ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("profile"),
                });
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("profile"),
                    timestamp_writes: None,
                });
                pass.set_bind_group(0, &self.bg0[self.cur], &[]);
                pass.set_bind_group(1, &self.bg1, &[]);
                for _ in 0..reps {
                    if with_tick {
                        self.dispatch(&mut pass, &pp.tick, (1, 1));
                    }
                    for (pipe, g) in seq {
                        self.dispatch(&mut pass, pipe, *g);
                    }
                }
            }
            self.ctx.queue.submit([enc.finish()]);
            self.finish();
            t0.elapsed().as_secs_f64() * 1000.0 / f64::from(reps.max(1))
        };
        let sg = (p.sphere_gx, p.sphere_gy);
        set_rebuilding(false);
        let forces = time(&[(&pp.forces, sg)], false);
        let tick = time(&[], true);
        set_rebuilding(true);
        let bg = (p.bucket_gx, p.bucket_gy);
        let bin_forces = time(&[(&pp.bin, sg), (&pp.forces, sg)], false);
        let sorted = time(
            &[(&pp.bin, sg), (&pp.sort_cells, bg), (&pp.forces, sg)],
            false,
        );
        let all = time(
            &[
                (&pp.bin, sg),
                (&pp.sort_cells, bg),
                (&pp.neighbors, (p.clump_gx, p.clump_gy)),
                (&pp.forces, sg),
            ],
            false,
        );
        set_rebuilding(false);
        let integrate = time(&[(&pp.integrate, (p.clump_gx, p.clump_gy))], false);
        vec![
            ("dem_tick".into(), tick),
            ("dem_bin".into(), (bin_forces - forces).max(0.0)),
            ("dem_sort_cells".into(), (sorted - bin_forces).max(0.0)),
            ("dem_neighbors".into(), (all - sorted).max(0.0)),
            ("dem_forces".into(), forces),
            ("dem_integrate".into(), integrate),
        ]
    }

    /// Upload the mirrors, then load world `wi`'s tangential history from a CPU-reference
    /// map (`World::history` keys) into the spring tables, so a GPU step can start from a
    /// CPU state with loaded springs (the neighbour lists are rebuilt at the next step).
    /// Returns how many pair entries will be dropped there because their spheres are
    /// farther apart than r_a + r_b + skin, so no list holds them (none are expected:
    /// every contact is within the skin).
    pub fn load_history(
        &mut self,
        wi: usize,
        history: &crate::cpu::dem::IntMap<(u32, u32), Vec3>,
    ) -> Result<usize, DemError> {
        self.push()?;
        let slot = self.slots[wi];
        let w = &self.worlds[wi];
        let spheres = w.spheres();
        let ns = spheres.len();
        let cap = SPRING_CAP as usize;
        let ws = WALL_SLOTS as usize;
        let mut tables: Vec<Vec<(u32, Vec3)>> = vec![Vec::new(); ns];
        let mut wall_hist = vec![0.0f32; ns * ws * 3];
        let mut masks = vec![[0u32; 4]; ns];
        let mut slot_of_wall = Vec::new();
        let mut s0 = 0usize;
        for wall in &w.walls {
            slot_of_wall.push(s0);
            s0 += wall.faces();
        }
        let skin = self.params.skin;
        let mut missing = 0;
        for (&(a, b), v) in history {
            if *v == Vec3::ZERO {
                continue;
            }
            let a = a as usize;
            if b >= crate::cpu::dem::WALL_KEY {
                let wk = ((b - crate::cpu::dem::WALL_KEY) / 8) as usize;
                let f = ((b - crate::cpu::dem::WALL_KEY) % 8) as usize;
                let s = slot_of_wall[wk] + f;
                wall_hist[(a * ws + s) * 3..(a * ws + s) * 3 + 3].copy_from_slice(&v.to_array());
                masks[a][2] |= 1 << s;
                continue;
            }
            let b = b as usize;
            let (pa, ra, _) = spheres[a];
            let (pb, rb, _) = spheres[b];
            if (pa - pb).length() >= ra + rb + skin {
                missing += 1;
                continue;
            }
            tables[a].push(((slot.sphere_base + b) as u32, *v));
            tables[b].push(((slot.sphere_base + a) as u32, *v));
        }
        let mut sp = vec![[0.0f32; 4]; ns * cap];
        for (i, t) in tables.iter_mut().enumerate() {
            if t.len() > cap {
                return Err(DemError::Overflow {
                    buffer: "springs",
                    capacity: cap as u64,
                    needed: t.len() as u64,
                    hint: " (loaded springs per sphere in the CPU state)",
                });
            }
            // Any order serves (the shader searches a table); ascending keeps it unique.
            t.sort_by_key(|e| e.0);
            for (k, (j, v)) in t.iter().enumerate() {
                sp[i * cap + k] = [v.x, v.y, v.z, *j as f32];
            }
            masks[i][0] = t.len() as u32;
        }
        let q = &self.ctx.queue;
        q.write_buffer(
            &self.bufs.springs[self.cur],
            (slot.sphere_base * cap * 16) as u64,
            bytemuck::cast_slice(&sp),
        );
        q.write_buffer(
            &self.bufs.wall_hist,
            (slot.sphere_base * ws * 12) as u64,
            bytemuck::cast_slice(&wall_hist),
        );
        q.write_buffer(
            &self.bufs.sphere_aux,
            (slot.sphere_base * 16) as u64,
            bytemuck::cast_slice(&masks),
        );
        self.finish();
        Ok(missing)
    }

    /// Run only the neighbour-list stages now, for every world, from the spheres as the
    /// last upload or step placed them (a rebuild without a step: `dem_tick` is not run,
    /// the buckets are emptied again by `dem_forces`'s rule in a pass of its own).
    pub fn rebuild_lists(&mut self) -> Result<(), DemError> {
        self.push()?;
        let nw = self.worlds.len();
        let flags: Vec<u32> = (0..2 * nw).map(|k| u32::from(k % 2 == 1)).collect();
        self.ctx
            .queue
            .write_buffer(&self.bufs.world_flags, 0, bytemuck::cast_slice(&flags));
        let p = self.params;
        let pp = self.pipes;
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("rebuild"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("rebuild"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.bg0[self.cur], &[]);
            self.dispatch(&mut pass, &pp.pose, (p.clump_gx, p.clump_gy));
            for (_, pipe, _, g) in self.rebuild_stages() {
                self.dispatch(&mut pass, pipe, g);
            }
        }
        self.ctx.queue.submit([enc.finish()]);
        self.needs_pose = false;
        // Empty the buckets (what `dem_forces` does on a rebuild step) without a step.
        let zeros = vec![0u32; self.params.n_buckets as usize];
        self.ctx
            .queue
            .write_buffer(&self.bufs.cell_count, 0, bytemuck::cast_slice(&zeros));
        // The lists are fresh: no request is left.
        self.ctx.queue.write_buffer(
            &self.bufs.world_flags,
            0,
            bytemuck::cast_slice(&vec![0u32; 2 * nw]),
        );
        self.finish();
        let st = self.read_status();
        if st[status::CELL_NEED] != 0 {
            return Err(DemError::Overflow {
                buffer: "cell_slots",
                capacity: u64::from(CELL_CAP),
                needed: u64::from(st[status::CELL_NEED]),
                hint: " (spheres per hash bucket)",
            });
        }
        Ok(())
    }

    /// Run one neighbour-list stage (`dem_bin`, `dem_sort_cells` or `dem_neighbors`) alone
    /// now, every world marked as rebuilding, on the state as the last upload, step or
    /// stage left it (uploading the mirrors first and placing the spheres if needed), and
    /// leave the buckets as the stage left them: for tests that check a stage against its
    /// CPU mirror. Panics on another name.
    pub fn run_list_stage(&mut self, name: &str) -> Result<(), DemError> {
        self.push()?;
        let nw = self.worlds.len();
        let flags: Vec<u32> = (0..2 * nw).map(|k| u32::from(k % 2 == 1)).collect();
        self.ctx
            .queue
            .write_buffer(&self.bufs.world_flags, 0, bytemuck::cast_slice(&flags));
        let (_, pipe, _, g) = self
            .rebuild_stages()
            .into_iter()
            .find(|s| s.0 == name)
            .unwrap_or_else(|| panic!("{name} is not a neighbour-list stage"));
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(name) });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(name),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.bg0[self.cur], &[]);
            if self.needs_pose {
                let p = self.params;
                self.dispatch(&mut pass, &self.pipes.pose, (p.clump_gx, p.clump_gy));
            }
            self.dispatch(&mut pass, pipe, g);
        }
        self.ctx.queue.submit([enc.finish()]);
        self.needs_pose = false;
        self.finish();
        Ok(())
    }

    /// The hash buckets of world `wi`: for each, the sphere ids it holds (world-local),
    /// in slot order (at most `CELL_CAP`).
    pub fn read_buckets(&self, wi: usize) -> Vec<Vec<u32>> {
        let slot = self.slots[wi];
        let nb = slot.table_mask as usize + 1;
        let cap = CELL_CAP as usize;
        let tb = slot.table_base as usize;
        let counts = self.read_range::<u32>(&self.bufs.cell_count, tb, nb);
        let ids = self.read_range::<u32>(&self.bufs.cell_slots, tb * cap, nb * cap);
        (0..nb)
            .map(|b| {
                ids[b * cap..b * cap + (counts[b] as usize).min(cap)]
                    .iter()
                    .map(|j| j.wrapping_sub(slot.sphere_base as u32))
                    .collect()
            })
            .collect()
    }

    /// Overwrite the hash buckets of world `wi` with `buckets` (world-local sphere ids, at
    /// most `CELL_CAP` each, one entry per bucket of the world's table): for the
    /// stage-alone test of `dem_sort_cells`. Panics on a wrong bucket count or size.
    pub fn write_buckets(&self, wi: usize, buckets: &[Vec<u32>]) {
        let slot = self.slots[wi];
        let nb = slot.table_mask as usize + 1;
        let cap = CELL_CAP as usize;
        assert_eq!(buckets.len(), nb, "one entry per bucket");
        let mut counts = vec![0u32; nb];
        let mut ids = vec![0u32; nb * cap];
        for (b, content) in buckets.iter().enumerate() {
            assert!(content.len() <= cap, "at most CELL_CAP per bucket");
            counts[b] = content.len() as u32;
            for (k, j) in content.iter().enumerate() {
                ids[b * cap + k] = j + slot.sphere_base as u32;
            }
        }
        let tb = slot.table_base as u64;
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.cell_count, tb * 4, bytemuck::cast_slice(&counts));
        q.write_buffer(
            &self.bufs.cell_slots,
            tb * 4 * cap as u64,
            bytemuck::cast_slice(&ids),
        );
        self.finish();
    }

    /// The neighbour lists of world `wi` (world-local sphere ids) and the sphere
    /// positions they were built from (m), as the GPU holds them.
    pub fn read_lists(&self, wi: usize) -> (Vec<Vec<u32>>, Vec<[f32; 3]>) {
        let slot = self.slots[wi];
        let ns = self.worlds[wi].sphere_count();
        let cap = NBR_CAP as usize;
        let ids = self.read_range::<u32>(&self.bufs.nbr, slot.sphere_base * cap, ns * cap);
        let counts = self.read_range::<u32>(&self.bufs.nbr_count, slot.sphere_base, ns);
        let pos = self.read_range::<[f32; 4]>(&self.bufs.ref_pos, slot.sphere_base, ns);
        let lists = (0..ns)
            .map(|i| {
                ids[i * cap..i * cap + (counts[i] as usize).min(cap)]
                    .iter()
                    .map(|j| j.wrapping_sub(slot.sphere_base as u32))
                    .collect()
            })
            .collect();
        (lists, pos.iter().map(|p| [p[0], p[1], p[2]]).collect())
    }

    /// Mean length of the neighbour lists (partners within r_i + r_j + skin) over the
    /// active spheres of all worlds.
    pub fn mean_list_length(&self) -> f64 {
        let counts =
            self.read_range::<u32>(&self.bufs.nbr_count, 0, self.params.n_spheres as usize);
        let active: Vec<u32> = counts.into_iter().filter(|c| *c > 0).collect();
        active.iter().map(|c| f64::from(*c)).sum::<f64>() / active.len().max(1) as f64
    }
}
