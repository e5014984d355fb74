// Stage `dem_scan_blocks` (rebuild only): exclusive prefix sum of the cell counters within
// blocks of SCAN_BLOCK cells (256 threads x 4 cells, Hillis-Steele in workgroup memory);
// each block's total goes to block_sums for `dem_scan_sums`.
//!include shared/index.wgsl
//!include shared/dem.wgsl
//!include shared/scan.wgsl

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let block = wg.x;
    let base = block * SCAN_BLOCK + li * 4u;
    var v: array<u32, 4>;
    var s = 0u;
    for (var k = 0u; k < 4u; k++) {
        let idx = base + k;
        var c = 0u;
        if (idx <= params.table_mask) {
            c = atomicLoad(&cell_count[idx]);
        }
        v[k] = s;
        s += c;
    }
    let incl = workgroup_inclusive_scan(li, s);
    let excl = incl - s;
    for (var k = 0u; k < 4u; k++) {
        let idx = base + k;
        if (idx <= params.table_mask) {
            cell_start[idx] = excl + v[k];
        }
    }
    if (li == 255u) {
        block_sum_set(block, incl); // the block total
    }
}
