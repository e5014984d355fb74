// Stage `dem_bin` (rebuild steps only, indirect): each active sphere of a world that
// rebuilds this step takes a slot of its hash bucket (the counter's old value), and
// records its position as the reference of the skin test. Buckets hold CELL_CAP spheres;
// more raises ST_CELL_NEED with the occupancy seen. The counters are zeroed again by
// `dem_forces` of the same step, once `dem_neighbors` has read them, so a rebuild costs
// no pass over the table.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = live_sphere(gid);
    if (i == NO_SLOT) {
        return;
    }
    let info = sphere_info[i];
    if (info.z == 0u || worlds[info.y].enabled == 0u || !rebuilding(info.y)) {
        return;
    }
    let p = sphere_state[2u * i].xyz;
    let c = cell_hash(cell_coord(p), info.y);
    let slot = atomicAdd(&cell_count[c], 1u);
    if (slot < CELL_CAP) {
        cell_slots[c * CELL_CAP + slot] = i;
    } else {
        atomicMax(&status[ST_CELL_NEED], slot + 1u);
    }
    sphere_cell[i] = c;
    ref_pos[i] = vec4<f32>(p, 0.0);
}
