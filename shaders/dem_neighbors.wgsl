// Stage `dem_neighbors` (rebuild only): each active sphere lists the spheres of other
// clumps of its world within r_i + r_j + skin (27 cells of the hashed grid), in ascending
// id order, and carries each kept partner's tangential history over from its previous
// list (both lists are sorted: one merge walk). A sphere owns its slots, so the update is
// in place. More than NBR_CAP partners raises ST_NBR_NEED with the count seen.
//!include shared/index.wgsl
//!include shared/dem.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = linear_index(gid, params.sphere_gx);
    if (i >= params.n_spheres) {
        return;
    }
    let base = i * NBR_CAP;
    if (sphere_cell[i].x == INVALID) {
        nbr_count[i] = 0u;
        return;
    }
    let info = sphere_info[i];
    let pi = sphere_state[2u * i];
    let cc = cell_coord(pi.xyz);
    var list: array<u32, NBR_CAP>;
    var n = 0u;
    var need = 0u;
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let h = cell_hash(cc + vec3<i32>(dx, dy, dz), info.y);
                let begin = cell_begin(h);
                let cnt = atomicLoad(&cell_count[h]);
                for (var k = 0u; k < cnt; k++) {
                    let j = sorted[begin + k];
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
                    var m = 0u;
                    while (m < n && list[m] < j) {
                        m++;
                    }
                    if (m < n && list[m] == j) {
                        continue; // same bucket reached from two cells
                    }
                    need++;
                    if (n < NBR_CAP) {
                        var s = n;
                        while (s > m) {
                            list[s] = list[s - 1u];
                            s--;
                        }
                        list[m] = j;
                        n++;
                    }
                }
            }
        }
    }
    if (need > NBR_CAP) {
        atomicMax(&status[ST_NBR_NEED], need);
        atomicMax(&status[ST_WORLDS + 2u * info.y], need);
    }
    // Carry the history over: only the old slots with a loaded spring (a mask bit) can
    // carry one, so only those are read; both lists are ascending.
    let old_n = min(nbr_count[i], NBR_CAP);
    let aux = sphere_aux[i];
    var old_ids: array<u32, NBR_CAP>;
    var old_h: array<vec3<f32>, NBR_CAP>;
    var loaded = 0u;
    if (any(aux.xy != vec2<u32>(0u))) {
        for (var k = 0u; k < old_n; k++) {
            if (mask_has(aux.xy, k)) {
                old_ids[loaded] = nbr[base + k];
                old_h[loaded] = hist_get(base + k);
                loaded++;
            }
        }
    }
    var nm = vec2<u32>(0u);
    var o = 0u;
    for (var k = 0u; k < n; k++) {
        let j = list[k];
        while (o < loaded && old_ids[o] < j) {
            o++;
        }
        // A slot without a mask bit is never read, so only carried springs are stored.
        if (o < loaded && old_ids[o] == j) {
            hist_set(base + k, old_h[o]);
            nm = mask_with(nm, k);
        }
        nbr[base + k] = j;
    }
    nbr_count[i] = n;
    sphere_aux[i] = vec4<u32>(nm, aux.z, aux.w);
}
