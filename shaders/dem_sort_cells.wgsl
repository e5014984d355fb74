// Stage `dem_sort_cells` (rebuild steps only, indirect, one invocation per hash bucket):
// sorts the sphere ids of each occupied bucket into ascending order. `dem_bin` fills a
// bucket in the order its atomic counter hands out slots, which varies from run to run;
// sorted, a bucket's content depends on the world's positions only, so the lists that
// `dem_neighbors` builds from it (cells in a fixed order, each bucket in id order) are
// deterministic without sorting each list. Buckets of worlds that do not rebuild are
// empty (emptied by `dem_forces` after every rebuild), so they cost one load.
// CPU mirror: gpudem::cpu::neighbors::dem_sort_cells.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = linear_index(gid, params.bucket_gx);
    if (b >= params.n_buckets) {
        return;
    }
    let n = min(atomicLoad(&cell_count[b]), CELL_CAP);
    if (n < 2u) {
        return;
    }
    let base = b * CELL_CAP;
    for (var k = 1u; k < n; k++) {
        let v = cell_slots[base + k];
        var m = k;
        while (m > 0u && cell_slots[base + m - 1u] > v) {
            cell_slots[base + m] = cell_slots[base + m - 1u];
            m--;
        }
        cell_slots[base + m] = v;
    }
}
