// Stage `dem_hash_count` (rebuild only): each active sphere finds its cell in the hashed
// grid, counts itself there (its slot = the counter's old value) and records its
// position as the reference for the skin test.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.sphere_gx);
    if (i >= params.n_spheres) {
        return;
    }
    let info = sphere_info[i];
    if (info.z == 0u || worlds[info.y].enabled == 0u) {
        sphere_cell[i] = vec2<u32>(INVALID, 0u);
        return;
    }
    let p = sphere_state[2u * i].xyz;
    let c = cell_hash(cell_coord(p), info.y);
    let slot = atomicAdd(&cell_count[c], 1u);
    sphere_cell[i] = vec2<u32>(c, slot);
    ref_pos[i] = vec4<f32>(p, 0.0);
}
