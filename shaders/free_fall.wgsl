// Stage `free_fall`: free spheres under gravity, semi-implicit (symplectic) Euler:
//   v_{n+1} = v_n + g dt,   x_{n+1} = x_n + v_{n+1} dt.
// CPU mirror: src/cpu/free_fall.rs (same names, same binding order).
// Host twin of FreeFallParams: gpudem::gpu::free_fall::FreeFallParams (layout tested with naga).
//!include shared/index.wgsl

struct FreeFallParams {
    gravity: vec3<f32>,   // m/s^2
    dt: f32,              // s, from the config, never a constant here
    count: u32,           // number of spheres
    grid_x: u32,          // workgroups along x of the dispatch
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: FreeFallParams;
// xyz: position, m; w: radius, m (carried, unused by this stage)
@group(0) @binding(1) var<storage, read_write> positions: array<vec4<f32>>;
// xyz: velocity, m/s; w: unused
@group(0) @binding(2) var<storage, read_write> velocities: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.grid_x);
    if (i >= params.count) {
        return;
    }
    let v = velocities[i].xyz + params.gravity * params.dt;
    positions[i] = vec4<f32>(positions[i].xyz + v * params.dt, positions[i].w);
    velocities[i] = vec4<f32>(v, velocities[i].w);
}
