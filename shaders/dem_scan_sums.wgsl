// Stage `dem_scan_sums` (rebuild only, one workgroup): exclusive prefix sum of the block
// totals in place; each thread scans a contiguous run, then the runs' totals are scanned
// in workgroup memory.
//!include shared/index.wgsl
//!include shared/dem.wgsl
//!include shared/scan.wgsl

@compute @workgroup_size(256)
fn main(@builtin(local_invocation_index) li: u32) {
    let n = params.n_blocks;
    let chunk = (n + 255u) / 256u;
    let start = li * chunk;
    var s = 0u;
    for (var k = 0u; k < chunk; k++) {
        let idx = start + k;
        if (idx < n) {
            s += block_sum(idx);
        }
    }
    let incl = workgroup_inclusive_scan(li, s);
    var run = incl - s;
    for (var k = 0u; k < chunk; k++) {
        let idx = start + k;
        if (idx < n) {
            let c = block_sum(idx);
            block_sum_set(idx, run);
            run += c;
        }
    }
}
