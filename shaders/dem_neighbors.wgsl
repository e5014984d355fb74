// Stage `dem_neighbors` (rebuild steps only, indirect): each active sphere of a world
// that rebuilds this step lists the spheres of other
// clumps of its world within r_i + r_j + skin (27 cells of the hashed grid), in ascending
// id order, sorted by insertion straight into its own slots of `nbr` (no private array:
// they are zero-initialised and spilled on SIMD CPU drivers). A partner is taken only
// from its own cell (two cells sharing a hash bucket would list it twice otherwise).
// Springs are keyed by partner id (`springs_in`), so nothing is carried over here.
// More than NBR_CAP partners raises ST_NBR_NEED with the count seen.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.sphere_gx);
    if (i >= params.n_spheres) {
        return;
    }
    let base = i * NBR_CAP;
    let info = sphere_info[i];
    if (info.z == 0u || worlds[info.y].enabled == 0u || !rebuilding(info.y)) {
        return;
    }
    let pi = sphere_state[2u * i];
    let cc = cell_coord(pi.xyz);
    var n = 0u;
    var need = 0u;
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let cell = cc + vec3<i32>(dx, dy, dz);
                let h = cell_hash(cell, info.y);
                let cnt = min(atomicLoad(&cell_count[h]), CELL_CAP);
                for (var k = 0u; k < cnt; k++) {
                    let j = cell_slots[h * CELL_CAP + k];
                    if (j == i) {
                        continue;
                    }
                    let ij = sphere_info[j];
                    if (ij.y != info.y || ij.x == info.x) {
                        continue;
                    }
                    let pj = sphere_state[2u * j];
                    let d = pi.xyz - pj.xyz;
                    let cut = pi.w + pj.w + params.skin;
                    if (dot(d, d) >= cut * cut) {
                        continue;
                    }
                    if (any(cell_coord(pj.xyz) != cell)) {
                        continue; // listed from its own cell only
                    }
                    need++;
                    if (n < NBR_CAP) {
                        var s = n;
                        while (s > 0u && nbr[base + s - 1u] > j) {
                            nbr[base + s] = nbr[base + s - 1u];
                            s--;
                        }
                        nbr[base + s] = j;
                        n++;
                    }
                }
            }
        }
    }
    if (need > NBR_CAP) {
        atomicMax(&status[ST_NBR_NEED], need);
        atomicMax(&status[ST_WORLDS + ST_PER_WORLD * info.y], need);
    }
    nbr_count[i] = n;
}
