// Shared: the DEM state layout and the bindings of every dem_* stage (one bind group, same
// binding numbers everywhere). Host twins: gpudem::gpu::dem::{SimParams, WorldParams,
// GpuWall, GpuClump} in src/gpu/dem/layout.rs (sizes and offsets tested against naga in tests/).
// Units: SI (m, s, kg, N). Nothing physical is a constant here: every material value,
// the time step and gravity come from `worlds` (per world) or `params`.

const NBR_CAP: u32 = 56u;      // neighbour slots per sphere (host: NBR_CAP)
const SPRING_CAP: u32 = 24u;   // loaded tangential springs per sphere (host: SPRING_CAP)
const WALL_SLOTS: u32 = 8u;    // wall-face history slots per sphere (host: WALL_SLOTS)
const MAX_WALLS: u32 = 4u;     // walls per world (host: MAX_WALLS)
const CELL_CAP: u32 = 32u;     // sphere slots per hash bucket (host: CELL_CAP)
const MAX_SPEED: f32 = 50.0;   // m/s; host: cpu::dem::MAX_SPEED

// status[] slots (host: STATUS_*)
const ST_CELL_NEED: u32 = 0u;  // largest bucket occupancy seen above CELL_CAP
const ST_NBR_NEED: u32 = 1u;   // largest neighbour count seen above NBR_CAP (0: no overflow)
const ST_BAD_CLUMP: u32 = 2u;  // 1 + index of a clump with a non-finite or exploding state
const ST_REBUILDS: u32 = 3u;   // world neighbour-list rebuilds done (statistics)
const ST_BAD_KIND: u32 = 4u;   // 1: non-finite, 2: faster than MAX_SPEED
const ST_WALL_SLOT: u32 = 5u;  // 1 + a wall face slot >= WALL_SLOTS (config error)
const ST_SPRING_NEED: u32 = 6u; // largest loaded-spring count seen above SPRING_CAP
const ST_MESH_CLAIMS: u32 = 7u; // largest count of carried mesh springs above MESH_CLAIMS
const ST_WORLDS: u32 = 8u;     // then per world w (ST_PER_WORLD words): [+0] neighbour count
                               // needed above NBR_CAP, [+1] bad-state kind (as ST_BAD_KIND),
                               // [+2] loaded springs needed above SPRING_CAP
const ST_PER_WORLD: u32 = 3u;

struct SimParams {
    n_spheres: u32,      // sphere slots over all worlds
    n_clumps: u32,       // clump slots over all worlds
    n_worlds: u32,
    n_buckets: u32,      // hash buckets over all worlds
    n_live_spheres: u32, // entries of live_spheres (the per-sphere stages' invocations)
    sphere_gx: u32,      // dispatch grid (workgroups along x, y) over spheres
    sphere_gy: u32,
    clump_gx: u32,       // ... over clumps
    clump_gy: u32,
    bucket_gx: u32,      // ... over hash buckets
    bucket_gy: u32,
    n_live_clumps: u32,  // entries of live_clumps (the per-clump stages' invocations)
    cell_size: f32,      // m, >= largest sphere diameter + skin
    skin: f32,           // m, Verlet margin of the neighbour lists
    roll_springs: u32,   // vec4 offset of the rolling springs (EPSD) in the spring tables
    roll_walls: u32,     // f32 offset of the rolling wall springs in wall_hist
}

// A wall. a.w: kind (0 none, 1 plane, 2 cylinder, 3 box); b.w: first history slot.
// plane: a.xyz point, b.xyz unit normal into the free side.
// cylinder (vertical axis, hollow, finite): a.xyz (axis x, axis y, bottom z at t = 0),
//   b.xyz (height, inner radius, thickness), c.xyz velocity, c.w start time of the motion.
// box (seen from inside): a.xyz lower corner, b.xyz upper corner; faces -x,+x,-y,+y,-z,+z.
struct Wall {
    a: vec4<f32>,
    b: vec4<f32>,
    c: vec4<f32>,
}

struct WorldParams {
    gravity: vec3<f32>,  // m/s^2
    dt: f32,             // s, this world's time step
    t0: f32,             // s, world time at the start of this submission batch
    enabled: u32,        // 0: masked (finished) world
    n_walls: u32,
    rolling_radius: u32, // 0: contact distance (EDEM), 1: effective radius
    clamp_attractive: u32,
    table_base: u32,     // this world's first hash bucket
    table_mask: u32,     // its bucket count - 1 (a power of two)
    rolling_torsion: u32, // 1: the rolling torque keeps its normal part (EDEM), 0: removed
    rolling_model: u32,  // ROLLING_CDT (0) or ROLLING_EPSD (1)
    tangential_limit: u32, // LIMIT_SPRING_AND_DAMPING (0) or LIMIT_SPRING (1)
    mesh_base: u32,      // word offset of its first mesh header in mesh_data
    n_meshes: u32,       // its mesh walls (see shared/mesh.wgsl)
    seed_seed: vec4<f32>,   // E* (Pa), G* (Pa), beta, mu_s
    seed_seed_r: vec4<f32>, // (mu_r, cohesion energy density J/m^3, EPSD rolling dashpot eta_r (the world's), 0)
    seed_wall: vec4<f32>,
    seed_wall_r: vec4<f32>, // (mu_r, cohesion energy density J/m^3, eta_r as in seed_seed_r, 0)
    walls: array<Wall, 4>,
}

struct Clump {
    pos: vec4<f32>,      // xyz centre of mass, m; w mass, kg
    vel: vec4<f32>,      // xyz velocity, m/s
    q: vec4<f32>,        // orientation quaternion (x, y, z, w), body -> world
    w_body: vec4<f32>,   // xyz angular velocity in the body frame, rad/s
    inertia: vec4<f32>,  // xyz principal inertia, kg m^2
    w_world: vec4<f32>,  // xyz angular velocity in the world frame (derived), rad/s
}

@group(0) @binding(0) var<uniform> params: SimParams;
@group(0) @binding(1) var<storage, read_write> worlds: array<WorldParams>;
@group(0) @binding(2) var<storage, read_write> world_steps: array<u32>;
@group(0) @binding(3) var<storage, read_write> status: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> clumps: array<Clump>;
// (world, first sphere, sphere count, active)
@group(0) @binding(5) var<storage, read_write> clump_info: array<vec4<u32>>;
// body-frame offset xyz (m), radius w (m)
@group(0) @binding(6) var<storage, read_write> sphere_local: array<vec4<f32>>;
// (clump, world, active, 0)
@group(0) @binding(7) var<storage, read_write> sphere_info: array<vec4<u32>>;
// [2i]: world position xyz, radius w; [2i+1]: velocity of the centre xyz
@group(0) @binding(8) var<storage, read_write> sphere_state: array<vec4<f32>>;
// [2i]: force xyz (N), w = bitcast(pair contacts | wall contacts << 16); [2i+1]: torque about the clump centre (N m)
@group(0) @binding(9) var<storage, read_write> sphere_load: array<vec4<f32>>;
// sphere position at the last neighbour-list rebuild
@group(0) @binding(10) var<storage, read_write> ref_pos: array<vec4<f32>>;
// neighbour lists: NBR_CAP partner sphere ids per sphere, in cell order (see dem_neighbors)
@group(0) @binding(11) var<storage, read_write> nbr: array<u32>;
@group(0) @binding(12) var<storage, read_write> nbr_count: array<u32>;
// loaded tangential springs as of the last step, SPRING_CAP per sphere: xyz the spring
// displacement (m), w the partner's sphere id as f32 (exact below 2^24); the first
// sphere_aux.x entries are valid, in the order of the neighbour list. `dem_forces` reads
// this table and writes `springs_out`; the host swaps the two every step.
@group(0) @binding(13) var<storage, read_write> springs_in: array<vec4<f32>>;
// tangential spring displacement per wall-face slot, 3 f32 (m)
@group(0) @binding(14) var<storage, read_write> wall_hist: array<f32>;
// spheres binned into each hash bucket at the last rebuild (zeroed again after it)
@group(0) @binding(15) var<storage, read_write> cell_count: array<atomic<u32>>;
// CELL_CAP sphere ids per bucket, in the order of the atomics, then ascending (dem_sort_cells)
@group(0) @binding(16) var<storage, read_write> cell_slots: array<u32>;
// the springs `dem_forces` writes this step (layout of springs_in)
@group(0) @binding(17) var<storage, read_write> springs_out: array<vec4<f32>>;
// per world w: [2w] a rebuild was asked for (by `dem_integrate`'s skin test or the host),
// [2w + 1] this step rebuilds (set by `dem_tick` from [2w])
@group(0) @binding(18) var<storage, read_write> world_flags: array<atomic<u32>>;
// the bucket each sphere was binned into at its world's last rebuild
@group(0) @binding(19) var<storage, read_write> sphere_cell: array<u32>;
// (loaded springs in springs_in, 0, wall slots with a loaded spring (bit mask),
// contacts: pairs | walls << 16)
@group(0) @binding(20) var<storage, read_write> sphere_aux: array<vec4<u32>>;
// the sphere and clump slots the per-sphere and per-clump stages visit, one invocation
// each: those of the active worlds' bodies (set by the host at each upload), so reserved
// capacity and finished worlds cost nothing
@group(0) @binding(21) var<storage, read_write> live_spheres: array<u32>;
@group(0) @binding(22) var<storage, read_write> live_clumps: array<u32>;
// mesh walls: headers, triangles, holder lists and grids (layout: src/gpu/dem/mesh.rs,
// read by shared/mesh.wgsl); mesh springs live in the spring tables, keyed
// params.n_spheres + triangle (the world's numbering)
@group(0) @binding(23) var<storage, read_write> mesh_data: array<u32>;

const NO_SLOT: u32 = 0xffffffffu;

// The sphere slot of this invocation of a per-sphere stage, or NO_SLOT.
fn live_sphere(gid: vec3<u32>) -> u32 {
    let k = linear_index(gid, params.sphere_gx);
    if (k >= params.n_live_spheres) {
        return NO_SLOT;
    }
    return live_spheres[k];
}

// The clump slot of this invocation of a per-clump stage, or NO_SLOT.
fn live_clump(gid: vec3<u32>) -> u32 {
    let k = linear_index(gid, params.clump_gx);
    if (k >= params.n_live_clumps) {
        return NO_SLOT;
    }
    return live_clumps[k];
}

fn cell_coord(p: vec3<f32>) -> vec3<i32> {
    return vec3<i32>(floor(p / params.cell_size));
}

// Hashed grid: each world has its own table of 2^k buckets (so a world rebuilds alone);
// cell coordinates hash into it. Two cells sharing a bucket only add candidates, which
// the own-cell test of `dem_neighbors` removes.
fn cell_hash_raw(c: vec3<i32>) -> u32 {
    return (bitcast<u32>(c.x) * 73856093u) ^ (bitcast<u32>(c.y) * 19349663u)
        ^ (bitcast<u32>(c.z) * 83492791u);
}

fn cell_hash(c: vec3<i32>, world: u32) -> u32 {
    return worlds[world].table_base + (cell_hash_raw(c) & worlds[world].table_mask);
}

fn rebuilding(world: u32) -> bool {
    return atomicLoad(&world_flags[2u * world + 1u]) != 0u;
}

fn is_finite3(v: vec3<f32>) -> bool {
    let b = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(b != vec3<u32>(0x7f800000u));
}

// The rolling half of a wall slot's history (EPSD), N m.
fn wall_roll_get(k: u32) -> vec3<f32> {
    let b = params.roll_walls + 3u * k;
    return vec3<f32>(wall_hist[b], wall_hist[b + 1u], wall_hist[b + 2u]);
}

fn wall_roll_set(k: u32, v: vec3<f32>) {
    let b = params.roll_walls + 3u * k;
    wall_hist[b] = v.x;
    wall_hist[b + 1u] = v.y;
    wall_hist[b + 2u] = v.z;
}

fn wall_hist_get(k: u32) -> vec3<f32> {
    return vec3<f32>(wall_hist[3u * k], wall_hist[3u * k + 1u], wall_hist[3u * k + 2u]);
}

fn wall_hist_set(k: u32, v: vec3<f32>) {
    wall_hist[3u * k] = v.x;
    wall_hist[3u * k + 1u] = v.y;
    wall_hist[3u * k + 2u] = v.z;
}
