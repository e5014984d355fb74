// Stage `dem_neighbors` (rebuild steps only, indirect, one invocation per clump): each
// active clump of a world that rebuilds this step lists, for each of its spheres, the
// spheres of other clumps of its world within r_i + r_j + skin, in a deterministic order:
// cells of the clump's box in z, y, x order, each bucket in ascending id (`dem_sort_cells`).
// The clump searches once for all its spheres: it visits the buckets of the cells that
// its bounding box (grown by the largest radius and the skin) touches, culls each
// candidate against the box, and only then tests it against each of its spheres, so a
// candidate is loaded once per clump instead of once per sphere (on SIMD CPU drivers
// every load is a gather: this is what a rebuild costs). Partners are appended to each
// sphere's slots of `nbr` (no sorting: measured, an insertion sort into ascending id cost
// 30 % of the stage). A partner is taken only
// from its own cell (two cells sharing a hash bucket would list it twice otherwise).
// Springs are keyed by partner id (`springs_in`), so nothing is carried over here.
// More than NBR_CAP partners raises ST_NBR_NEED with the count seen.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = live_clump(gid);
    if (c == NO_SLOT) {
        return;
    }
    let info = clump_info[c];
    let w = info.x;
    if (info.w == 0u || worlds[w].enabled == 0u || !rebuilding(w)) {
        return;
    }
    let s0 = info.y;
    let s1 = info.y + info.z;
    // The clump's box, spheres included; candidates within r_j + skin of it.
    var lo = vec3<f32>(3.0e38);
    var hi = vec3<f32>(-3.0e38);
    for (var s = s0; s < s1; s++) {
        let p = sphere_state[2u * s];
        lo = min(lo, p.xyz - vec3<f32>(p.w));
        hi = max(hi, p.xyz + vec3<f32>(p.w));
        nbr_count[s] = 0u;
    }
    let r_max = (params.cell_size - params.skin) * 0.5;
    let reach = vec3<f32>(r_max + params.skin);
    let c_lo = cell_coord(lo - reach);
    let c_hi = cell_coord(hi + reach);
    let base_t = worlds[w].table_base;
    let mask_t = worlds[w].table_mask;
    var need = 0u;
    for (var cz = c_lo.z; cz <= c_hi.z; cz++) {
        for (var cy = c_lo.y; cy <= c_hi.y; cy++) {
            for (var cx = c_lo.x; cx <= c_hi.x; cx++) {
                let cell = vec3<i32>(cx, cy, cz);
                let h = base_t + (cell_hash_raw(cell) & mask_t);
                let cnt = min(atomicLoad(&cell_count[h]), CELL_CAP);
                for (var k = 0u; k < cnt; k++) {
                    let j = cell_slots[h * CELL_CAP + k];
                    if (j >= s0 && j < s1) {
                        continue; // its own sphere
                    }
                    let pj = sphere_state[2u * j];
                    let out = max(max(lo - pj.xyz, pj.xyz - hi), vec3<f32>(0.0));
                    let near = pj.w + params.skin;
                    if (dot(out, out) >= near * near) {
                        continue;
                    }
                    if (any(cell_coord(pj.xyz) != cell)) {
                        continue; // listed from its own cell only
                    }
                    for (var s = s0; s < s1; s++) {
                        let ps = sphere_state[2u * s];
                        let d = ps.xyz - pj.xyz;
                        let cut = ps.w + pj.w + params.skin;
                        if (dot(d, d) >= cut * cut) {
                            continue;
                        }
                        let n = nbr_count[s];
                        need = max(need, n + 1u);
                        if (n < NBR_CAP) {
                            let base = s * NBR_CAP;
                            nbr[base + n] = j;
                        }
                        nbr_count[s] = n + 1u;
                    }
                }
            }
        }
    }
    for (var s = s0; s < s1; s++) {
        nbr_count[s] = min(nbr_count[s], NBR_CAP);
    }
    if (need > NBR_CAP) {
        atomicMax(&status[ST_NBR_NEED], need);
        atomicMax(&status[ST_WORLDS + ST_PER_WORLD * w], need);
    }
}
