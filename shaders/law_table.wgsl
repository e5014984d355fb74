// Stage `law_table`: the shared contact law evaluated on a table of independent cases, one
// invocation per case, for the kernel-level test of shaders/shared/contact.wgsl against
// hertz_mindlin() in src/physics/contact.rs (tests/law_table.rs). Not part of a step.
// Host twin of LawTableParams and the case layout: gpudem::gpu::law_table.
//!include shared/index.wgsl
//!include shared/contact.wgsl

struct LawTableParams {
    count: u32,    // cases
    grid_x: u32,   // workgroups along x of the dispatch
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: LawTableParams;
// 9 vec4 per case: (normal, overlap), (v_rel, r_eff), (w_rel, m_eff),
// (lever1, radius1, radius2 (< 0: wall), dt), (history, rolling torsion (0/1)), pair (E*, G*, beta, mu_s),
// (mu_r, cohesion k, rolling_radius (0 contact distance, 1 effective), clamp (0/1)),
// (rolling history, rolling model (0 CDT, 1 EPSD)), (tangential limit (0 spring and damping,
// 1 spring), rolling dashpot eta_r, 0, 0)
@group(0) @binding(1) var<storage, read> cases: array<vec4<f32>>;
// 4 vec4 per case: (force, 0), (rolling torque, 0), (history, 0), (rolling history, 0)
@group(0) @binding(2) var<storage, read_write> results: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.grid_x);
    if (i >= params.count) {
        return;
    }
    let b = 9u * i;
    let a = cases[b];
    let v = cases[b + 1u];
    let w = cases[b + 2u];
    let g = cases[b + 3u];
    let h = cases[b + 4u];
    let pair = cases[b + 5u];
    let o = cases[b + 6u];
    let rh = cases[b + 7u];
    let lim = cases[b + 8u];
    let inp = ContactIn(a.xyz, a.w, v.xyz, v.w, w.xyz, w.w, g.x, g.y, g.z, g.w);
    let out = hertz_mindlin(inp, pair, o.x, o.y, u32(rh.w), u32(o.z), u32(h.w), u32(o.w), u32(lim.x), lim.y, h.xyz, rh.xyz);
    results[4u * i] = vec4<f32>(out.force, 0.0);
    results[4u * i + 1u] = vec4<f32>(out.rolling, 0.0);
    results[4u * i + 2u] = vec4<f32>(out.hist, 0.0);
    results[4u * i + 3u] = vec4<f32>(out.roll_hist, 0.0);
}
