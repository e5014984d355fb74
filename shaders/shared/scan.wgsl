// Shared: inclusive Hillis-Steele prefix sum over a 256-thread workgroup, used by
// dem_scan_blocks and dem_scan_sums. Call from uniform control flow (it has barriers):
// each thread passes its value and gets the sum of the values of threads 0..=li.

var<workgroup> scan_sums: array<u32, 256>;

fn workgroup_inclusive_scan(li: u32, value: u32) -> u32 {
    scan_sums[li] = value;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off *= 2u) {
        var t = 0u;
        if (li >= off) {
            t = scan_sums[li - off];
        }
        workgroupBarrier();
        scan_sums[li] += t;
        workgroupBarrier();
    }
    return scan_sums[li];
}

