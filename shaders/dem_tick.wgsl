// Stage `dem_tick` (first dispatch of every step, one workgroup): advances each active
// world's step counter, turns each world's rebuild request (raised by `dem_integrate` or
// the host) into its "rebuilds this step" flag, and writes the indirect dispatch sizes of
// the neighbour-list stages: the sphere grid when some world rebuilds, zero workgroups
// otherwise, so a step without a rebuild costs two empty dispatches.
// The indirect buffer is group 1, bound only here: the stages dispatched from it never
// see it as storage.
//!include shared/index.wgsl
//!include shared/dem.wgsl

// [0..3] sphere grid, [3..6] clump grid, [6..9] bucket grid
@group(1) @binding(0) var<storage, read_write> indirect: array<u32>;

var<workgroup> any_rebuild: atomic<u32>;

@compute @workgroup_size(64)
fn main(@builtin(local_invocation_index) li: u32) {
    if (li == 0u) {
        atomicStore(&any_rebuild, 0u);
    }
    workgroupBarrier();
    for (var w = li; w < params.n_worlds; w += 64u) {
        var on = 0u;
        if (worlds[w].enabled != 0u) {
            world_steps[w] += 1u;
            on = atomicExchange(&world_flags[2u * w], 0u);
        }
        atomicStore(&world_flags[2u * w + 1u], on);
        if (on != 0u) {
            atomicAdd(&any_rebuild, 1u);
            atomicAdd(&status[ST_REBUILDS], 1u);
        }
    }
    workgroupBarrier();
    if (li == 0u) {
        let k = select(0u, 1u, atomicLoad(&any_rebuild) != 0u);
        indirect[0] = params.sphere_gx * k;
        indirect[1] = params.sphere_gy;
        indirect[2] = 1u;
        indirect[3] = params.clump_gx * k;
        indirect[4] = params.clump_gy;
        indirect[5] = 1u;
        indirect[6] = params.bucket_gx * k;
        indirect[7] = params.bucket_gy;
        indirect[8] = 1u;
    }
}
