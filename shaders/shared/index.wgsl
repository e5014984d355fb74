// Shared: invocation index for 1-D work laid out on a 2-D workgroup grid.
// Every gpudem stage uses @workgroup_size(64) (WORKGROUP_SIZE in src/gpu/context.rs);
// the host splits large dispatches over x and y to stay within
// max_compute_workgroups_per_dimension (dispatch_grid in src/gpu/context.rs).
const WORKGROUP_SIZE: u32 = 64u;

fn linear_index(gid: vec3<u32>, grid_x: u32) -> u32 {
    return gid.x + gid.y * grid_x * WORKGROUP_SIZE;
}
