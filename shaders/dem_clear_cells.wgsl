// Stage `dem_clear_cells` (rebuild only): zero the per-cell counters of the hashed grid.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = linear_index(gid, params.cell_gx);
    if (c > params.table_mask) {
        return;
    }
    atomicStore(&cell_count[c], 0u);
}
