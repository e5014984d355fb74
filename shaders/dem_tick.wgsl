// Stage `dem_tick` (first dispatch of every step, one workgroup): advances each active
// world's step counter, and turns the rebuild flag raised by `dem_integrate` into the
// indirect dispatch sizes of the neighbour-list stages (zero workgroups when no sphere
// moved more than skin/2), so a rebuild costs nothing on the steps that need none.
// The indirect buffer is group 1, bound only here: the stages dispatched from it never
// see it as storage.
//!include shared/index.wgsl
//!include shared/dem.wgsl

// [0..3] sphere grid, [3..6] cell grid, [6..9] scan blocks, [9..12] one workgroup
@group(1) @binding(0) var<storage, read_write> indirect: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) li: u32) {
    for (var w = li; w < params.n_worlds; w += 64u) {
        if (worlds[w].enabled != 0u) {
            world_steps[w] += 1u;
        }
    }
    if (li == 0u) {
        let on = atomicExchange(&status[ST_REBUILD], 0u) != 0u;
        let k = select(0u, 1u, on);
        indirect[0] = params.sphere_gx * k;
        indirect[1] = params.sphere_gy;
        indirect[2] = 1u;
        indirect[3] = params.cell_gx * k;
        indirect[4] = params.cell_gy;
        indirect[5] = 1u;
        indirect[6] = params.n_blocks * k;
        indirect[7] = 1u;
        indirect[8] = 1u;
        indirect[9] = k;
        indirect[10] = 1u;
        indirect[11] = 1u;
        if (on) {
            atomicAdd(&status[ST_REBUILDS], 1u);
        }
    }
}
