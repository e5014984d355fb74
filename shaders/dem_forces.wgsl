// Stage `dem_forces`: each active sphere evaluates every contact it takes part in and
// writes its own force and torque (no scatter, no float atomics). A sphere pair is
// evaluated by both spheres with the same arithmetic in canonical order (body 1 = the
// smaller sphere id, as in the CPU reference), the larger id taking the opposite force
// and rolling torque, so the two halves cancel exactly and both keep the same spring.
// Sums run in list order (deterministic, see `dem_neighbors`), then over walls and faces,
// then over mesh walls (shared/mesh.wgsl) in triangle order.
// Walls sit where they are at the world's time at the start of the step.
// Springs: the loaded ones of the last step are read from `springs_in` (keyed by partner
// id, in list order, so a cursor finds them; a rebuilt list is searched) and the new ones
// written to `springs_out`
// (only non-zero springs take a slot; a pair that separates simply is not written).
// Under EPSD a spring also has a rolling half (the rolling spring's torque), at the same
// index plus `params.roll_springs` (walls: `wall_roll_get`/`wall_roll_set`).
//!include shared/index.wgsl
//!include shared/dem.wgsl
//!include shared/contact.wgsl
//!include shared/walls.wgsl
//!include shared/quat.wgsl
//!include shared/mesh.wgsl

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = live_sphere(gid);
    if (i == NO_SLOT) {
        return;
    }
    let info = sphere_info[i];
    if (info.z == 0u || worlds[info.y].enabled == 0u) {
        return;
    }
    let wi = info.y;
    if (rebuilding(wi)) {
        // `dem_neighbors` has read the buckets: empty them for the next rebuild.
        atomicStore(&cell_count[sphere_cell[i]], 0u);
    }
    let dt = worlds[wi].dt;
    let seed_seed = worlds[wi].seed_seed;
    let mu_r_ss = worlds[wi].seed_seed_r.x;
    let coh_ss = worlds[wi].seed_seed_r.y;
    let rolling_radius = worlds[wi].rolling_radius;
    let rolling_torsion = worlds[wi].rolling_torsion;
    let clamp_att = worlds[wi].clamp_attractive;
    let limit = worlds[wi].tangential_limit;
    let rolling_model = worlds[wi].rolling_model;
    let epsd = rolling_model == ROLLING_EPSD;
    let roll_visc = worlds[wi].seed_seed_r.z; // the world's EPSD rolling dashpot ratio
    let roll_base = params.roll_springs;
    let si = sphere_state[2u * i];
    let ci_pos = clumps[info.x].pos;
    let ci_vel = clumps[info.x].vel.xyz;
    let ci_w = clumps[info.x].w_world.xyz;
    let aux = sphere_aux[i];
    let n_old = min(aux.x, SPRING_CAP);
    let old_wm = aux.z;
    let sbase = i * SPRING_CAP;
    var o = 0u;      // cursor in springs_in
    var n_new = 0u;  // springs written to springs_out
    var wm = 0u;
    var force = vec3<f32>(0.0);
    var torque = vec3<f32>(0.0);
    var pairs = 0u;
    let base = i * NBR_CAP;
    let cnt = nbr_count[i];
    // Pass 1: which listed partners touch (one distance test each), as a bit mask over
    // the list slots (NBR_CAP <= 64). Pass 2 evaluates only those, in list order, so a
    // SIMD group runs the law as often as its most-contacted lane touches, not as often
    // as its longest list is long (measured: 20-35 listed, 1-6 touching in a bed).
    var touch = vec2<u32>(0u);
    for (var k = 0u; k < cnt; k++) {
        let sj = sphere_state[2u * nbr[base + k]];
        let d = si.xyz - sj.xyz;
        // A margin of 1e-5 of the cut (f32 rounding of the squared test against pass 2's
        // length test): pass 2 re-tests exactly, so the margin only costs a rare extra lane.
        let cut = (si.w + sj.w) * 1.00001;
        if (dot(d, d) < cut * cut) {
            touch[k >> 5u] |= 1u << (k & 31u);
        }
    }
    loop {
        var k: u32;
        if (touch.x != 0u) {
            k = firstTrailingBit(touch.x);
            touch.x &= touch.x - 1u;
        } else if (touch.y != 0u) {
            k = 32u + firstTrailingBit(touch.y);
            touch.y &= touch.y - 1u;
        } else {
            break;
        }
        let j = nbr[base + k];
        let i_is_a = i < j;
        let sj = sphere_state[2u * j];
        let sa = select(sj, si, i_is_a);
        let sb = select(si, sj, i_is_a);
        let d = sa.xyz - sb.xyz;
        let dist = length(d);
        let overlap = sa.w + sb.w - dist;
        if (overlap <= 0.0 || dist <= 0.0) {
            continue;
        }
        pairs++;
        // The partner's clump; this sphere's own is already loaded.
        let cj = sphere_info[j].x;
        let cj_pos = clumps[cj].pos;
        let cj_vel = clumps[cj].vel.xyz;
        let cj_w = clumps[cj].w_world.xyz;
        let pa = select(cj_pos, ci_pos, i_is_a);
        let pb = select(ci_pos, cj_pos, i_is_a);
        let wa = select(cj_w, ci_w, i_is_a);
        let wb = select(ci_w, cj_w, i_is_a);
        let vca = select(cj_vel, ci_vel, i_is_a);
        let vcb = select(ci_vel, cj_vel, i_is_a);
        let nrm = d / dist;
        let cp = sa.xyz - nrm * (sa.w - overlap * 0.5);
        let va = vca + cross(wa, cp - pa.xyz);
        let vb = vcb + cross(wb, cp - pb.xyz);
        let inp = ContactIn(
            nrm, overlap, va - vb, sa.w * sb.w / (sa.w + sb.w),
            wa - wb, pa.w * pb.w / (pa.w + pb.w),
            length(cp - pa.xyz), sa.w, sb.w, dt);
        // The pair's spring of the last step: springs_in is in the last step's list
        // order, which is this step's unless the lists were rebuilt, so search forward
        // from the cursor first and wrap round only when that fails.
        var h = vec3<f32>(0.0);
        var rh = vec3<f32>(0.0);
        var found = n_old;
        for (var q = o; q < n_old; q++) {
            if (u32(springs_in[sbase + q].w) == j) {
                found = q;
                break;
            }
        }
        if (found == n_old) {
            for (var q = 0u; q < o; q++) {
                if (u32(springs_in[sbase + q].w) == j) {
                    found = q;
                    break;
                }
            }
        }
        if (found < n_old) {
            h = springs_in[sbase + found].xyz;
            if (epsd) {
                rh = springs_in[roll_base + sbase + found].xyz;
            }
            o = found + 1u;
        }
        let out = hertz_mindlin(inp, seed_seed, mu_r_ss, coh_ss, rolling_model, rolling_radius, rolling_torsion, clamp_att, limit, roll_visc, h, rh);
        if (any(out.hist != vec3<f32>(0.0)) || any(out.roll_hist != vec3<f32>(0.0))) {
            if (n_new < SPRING_CAP) {
                springs_out[sbase + n_new] = vec4<f32>(out.hist, f32(j));
                if (epsd) {
                    springs_out[roll_base + sbase + n_new] = vec4<f32>(out.roll_hist, 0.0);
                }
            }
            n_new++;
        }
        if (i_is_a) {
            force += out.force;
            torque += cross(cp - ci_pos.xyz, out.force) + out.rolling;
        } else {
            force -= out.force;
            torque += cross(cp - ci_pos.xyz, -out.force) - out.rolling;
        }
    }
    // Walls.
    let t = worlds[wi].t0 + f32(world_steps[wi] - 1u) * dt;
    let seed_wall = worlds[wi].seed_wall;
    let mu_r_sw = worlds[wi].seed_wall_r.x;
    let coh_sw = worlds[wi].seed_wall_r.y;
    var walls = 0u;
    let n_walls = min(worlds[wi].n_walls, MAX_WALLS);
    for (var wk = 0u; wk < n_walls; wk++) {
        let wall = worlds[wi].walls[wk];
        let faces = wall_faces(wall);
        let slot0 = u32(wall.b.w);
        for (var f = 0u; f < faces; f++) {
            let slot = slot0 + f;
            if (slot >= WALL_SLOTS) {
                atomicMax(&status[ST_WALL_SLOT], slot + 1u);
                continue;
            }
            let hk = i * WALL_SLOTS + slot;
            let bit = 1u << slot;
            let h = wall_face(wall, f, si.xyz, si.w, t);
            if (!h.hit) {
                if ((old_wm & bit) != 0u) {
                    wall_hist_set(hk, vec3<f32>(0.0));
                    if (epsd) {
                        wall_roll_set(hk, vec3<f32>(0.0));
                    }
                }
                continue;
            }
            walls++;
            let vi = ci_vel + cross(ci_w, h.point - ci_pos.xyz);
            let inp = ContactIn(
                h.normal, h.overlap, vi - h.vel, si.w, ci_w, ci_pos.w,
                length(h.point - ci_pos.xyz), si.w, -1.0, dt);
            var hold = vec3<f32>(0.0);
            var rhold = vec3<f32>(0.0);
            if ((old_wm & bit) != 0u) {
                hold = wall_hist_get(hk);
                if (epsd) {
                    rhold = wall_roll_get(hk);
                }
            }
            let out = hertz_mindlin(inp, seed_wall, mu_r_sw, coh_sw, rolling_model, rolling_radius, rolling_torsion, clamp_att, limit, roll_visc, hold, rhold);
            wall_hist_set(hk, out.hist);
            if (epsd) {
                wall_roll_set(hk, out.roll_hist);
            }
            if (any(out.hist != vec3<f32>(0.0)) || any(out.roll_hist != vec3<f32>(0.0))) {
                wm |= bit;
            }
            force += out.force;
            torque += cross(h.point - ci_pos.xyz, out.force) + out.rolling;
        }
    }
    // Mesh walls (shared/mesh.wgsl), after the walls, as the CPU reference sums them.
    // Their springs share the spring tables, keyed params.n_spheres + triangle.
    let n_meshes = worlds[wi].n_meshes;
    let r2 = si.w * si.w;
    let since = f32(world_steps[wi] - 1u) * dt;
    // Mesh springs a new contact of this sphere carried on this step (their keys).
    var claimed: array<u32, MESH_CLAIMS>;
    var n_claimed = 0u;
    for (var mk = 0u; mk < n_meshes; mk++) {
        let hh = worlds[wi].mesh_base + mk * MESH_HEADER;
        let pose = mesh_pose(hh, since);
        let local = quat_rotate(quat_conj(pose.rot), si.xyz - pose.pivot - pose.shift) + pose.pivot;
        let lo = md_v3(hh + 10u);
        let cell = md_f(hh + 13u);
        let dims = vec3<u32>(mesh_data[hh + 14u], mesh_data[hh + 15u], mesh_data[hh + 16u]);
        let hi = lo + vec3<f32>(dims) * cell;
        if (any(local < lo) || any(local >= hi)) {
            continue;
        }
        let g = min(vec3<u32>(max(floor((local - lo) / cell), vec3<f32>(0.0))), dims - vec3<u32>(1u));
        let at = mesh_data[hh + 17u] + (g.z * dims.y + g.y) * dims.x + g.x;
        let first = mesh_data[at];
        let last = mesh_data[at + 1u];
        let items = mesh_data[hh + 18u];
        let tris = mesh_data[hh + 19u];
        let key0 = params.n_spheres + mesh_data[hh + 20u];
        // The seed against this mesh's material.
        let mpair = vec4<f32>(md_f(hh + 22u), md_f(hh + 23u), md_f(hh + 24u), md_f(hh + 25u));
        let mu_r_m = md_f(hh + 26u);
        let coh_m = md_f(hh + 27u);
        // A compliant mesh's yield force, N (0: rigid).
        let fy_m = md_f(hh + 28u);
        for (var it = first; it < last; it++) {
            let tri = mesh_data[items + it];
            let rec = tris + tri * TRI_WORDS;
            let nr = tri_near(rec, local, si.w);
            if (!nr.near || nr.d2 >= r2) {
                continue;
            }
            if (!feature_is_mine(tris, tri, nr.feature, local, si.w)) {
                continue;
            }
            let dl = local - nr.q;
            let dist = length(dl);
            var nl: vec3<f32>;
            if (dist > 1e-12 * max(si.w, 1e-30)) {
                nl = dl / dist;
            } else {
                // The centre on the surface: the face normal (either side).
                let a = md_v3(rec);
                nl = normalize(cross(md_v3(rec + 3u) - a, md_v3(rec + 6u) - a));
            }
            let point = quat_rotate(pose.rot, nr.q - pose.pivot) + pose.pivot + pose.shift;
            let normal = quat_rotate(pose.rot, nl);
            let wv = mesh_velocity(hh, point, since);
            walls++;
            let key = key0 + tri;
            let vi = ci_vel + cross(ci_w, point - ci_pos.xyz);
            let inp = ContactIn(
                normal, yielded_overlap(si.w - dist, fy_m, mpair.x, si.w), vi - wv, si.w, ci_w, ci_pos.w,
                length(point - ci_pos.xyz), si.w, -1.0, dt);
            var src_q = NO_SLOT;
            for (var q = 0u; q < n_old; q++) {
                if (u32(springs_in[sbase + q].w) == key) {
                    src_q = q;
                    break;
                }
            }
            if (src_q == NO_SLOT) {
                // A new contact carries on the spring of the lowest-numbered triangle
                // sharing a corner with it that had one and has no contact now, unless an
                // earlier new contact took it (state::mesh::spring_source).
                var best = NO_SLOT;
                for (var kc = 0u; kc < 3u; kc++) {
                    let list = rec + 20u + 2u * kc;
                    let off = mesh_data[list];
                    let cnt = mesh_data[list + 1u];
                    for (var n = 0u; n < cnt; n++) {
                        let o = mesh_data[off + n];
                        if (o >= best) {
                            continue;
                        }
                        var qo = NO_SLOT;
                        for (var q = 0u; q < n_old; q++) {
                            if (u32(springs_in[sbase + q].w) == key0 + o) {
                                qo = q;
                                break;
                            }
                        }
                        if (qo == NO_SLOT) {
                            continue;
                        }
                        var taken = false;
                        for (var c = 0u; c < n_claimed; c++) {
                            taken = taken || claimed[c] == key0 + o;
                        }
                        if (taken) {
                            continue;
                        }
                        let on = tri_near(tris + o * TRI_WORDS, local, si.w);
                        if (on.near && on.d2 < r2 && feature_is_mine(tris, o, on.feature, local, si.w)) {
                            continue;
                        }
                        best = o;
                        src_q = qo;
                    }
                }
                if (best != NO_SLOT) {
                    if (n_claimed < MESH_CLAIMS) {
                        claimed[n_claimed] = key0 + best;
                    }
                    n_claimed++;
                }
            }
            var hold = vec3<f32>(0.0);
            var rhold = vec3<f32>(0.0);
            if (src_q != NO_SLOT) {
                hold = springs_in[sbase + src_q].xyz;
                if (epsd) {
                    rhold = springs_in[roll_base + sbase + src_q].xyz;
                }
            }
            let out = hertz_mindlin(inp, mpair, mu_r_m, coh_m, rolling_model, rolling_radius, rolling_torsion, clamp_att, limit, roll_visc, hold, rhold);
            if (any(out.hist != vec3<f32>(0.0)) || any(out.roll_hist != vec3<f32>(0.0))) {
                if (n_new < SPRING_CAP) {
                    springs_out[sbase + n_new] = vec4<f32>(out.hist, f32(key));
                    if (epsd) {
                        springs_out[roll_base + sbase + n_new] = vec4<f32>(out.roll_hist, 0.0);
                    }
                }
                n_new++;
            }
            force += out.force;
            torque += cross(point - ci_pos.xyz, out.force) + out.rolling;
        }
    }
    if (n_claimed > MESH_CLAIMS) {
        atomicMax(&status[ST_MESH_CLAIMS], n_claimed);
    }
    sphere_load[2u * i] = vec4<f32>(force, 0.0);
    sphere_load[2u * i + 1u] = vec4<f32>(torque, 0.0);
    if (n_new > SPRING_CAP) {
        atomicMax(&status[ST_SPRING_NEED], n_new);
        atomicMax(&status[ST_WORLDS + ST_PER_WORLD * wi + 2u], n_new);
    }
    sphere_aux[i] = vec4<u32>(min(n_new, SPRING_CAP), 0u, wm, pairs | (walls << 16u));
}
