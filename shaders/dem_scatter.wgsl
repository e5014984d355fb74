// Stage `dem_scatter` (rebuild only): the counting sort's scatter: sphere ids into their
// cell's range of `sorted`. The order within a cell follows the atomics of
// `dem_hash_count`; `dem_neighbors` sorts each list by id, so no result depends on it.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.sphere_gx);
    if (i >= params.n_spheres) {
        return;
    }
    let sc = sphere_cell[i];
    if (sc.x == INVALID) {
        return;
    }
    sorted[cell_begin(sc.x) + sc.y] = i;
}
