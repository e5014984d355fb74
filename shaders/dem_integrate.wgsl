// Stage `dem_integrate`: one invocation per clump sums its spheres' forces and torques in
// sphere order (the reduction, deterministic), adds gravity, integrates (translation
// semi-implicit Euler; rotation RK4 on the quaternion and Euler's equations, as
// rotate_rk4() in src/cpu/dem.rs), writes the spheres' new world positions and
// velocities, asks its world for a rebuild when a sphere has moved more than skin/2 since
// the last neighbour-list rebuild (its world's request flag), and ST_BAD_CLUMP on a non-finite or exploding state.
// Entry point `pose` does only the last part (after the host uploads state).
//!include shared/index.wgsl
//!include shared/dem.wgsl
//!include shared/quat.wgsl

fn w_dot(w: vec3<f32>, inertia: vec3<f32>, t_body: vec3<f32>) -> vec3<f32> {
    return (t_body - cross(w, inertia * w)) / inertia;
}

fn q_dot(q: vec4<f32>, w: vec3<f32>) -> vec4<f32> {
    return quat_mul(q, vec4<f32>(w, 0.0)) * 0.5;
}

struct QW {
    q: vec4<f32>,
    w: vec3<f32>,
}

fn rk4_f(q: vec4<f32>, w: vec3<f32>, inertia: vec3<f32>, torque: vec3<f32>) -> QW {
    let tb = quat_rotate(quat_conj(quat_normalize(q)), torque);
    return QW(q_dot(q, w), w_dot(w, inertia, tb));
}

// Write the clump's spheres from its pose; returns false if nothing moved past skin/2.
fn place_spheres(c: u32, cl: Clump, info: vec4<u32>) -> bool {
    var moved = false;
    for (var s = info.y; s < info.y + info.z; s++) {
        let loc = sphere_local[s];
        let p = cl.pos.xyz + quat_rotate(cl.q, loc.xyz);
        let v = cl.vel.xyz + cross(cl.w_world.xyz, p - cl.pos.xyz);
        sphere_state[2u * s] = vec4<f32>(p, loc.w);
        sphere_state[2u * s + 1u] = vec4<f32>(v, 0.0);
        let d = p - ref_pos[s].xyz;
        let half = params.skin * 0.5;
        if (dot(d, d) > half * half) {
            moved = true;
        }
    }
    return moved;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = live_clump(gid);
    if (c == NO_SLOT) {
        return;
    }
    let info = clump_info[c];
    if (info.w == 0u || worlds[info.x].enabled == 0u) {
        return;
    }
    let wp = worlds[info.x];
    let dt = wp.dt;
    var cl = clumps[c];
    var f = vec3<f32>(0.0);
    var tq = vec3<f32>(0.0);
    for (var s = info.y; s < info.y + info.z; s++) {
        f += sphere_load[2u * s].xyz;
        tq += sphere_load[2u * s + 1u].xyz;
    }
    let m = cl.pos.w;
    f += wp.gravity * m;
    let v = cl.vel.xyz + f / m * dt;
    let x = cl.pos.xyz + v * dt;
    let q = cl.q;
    let w = cl.w_body.xyz;
    let inertia = cl.inertia.xyz;
    let k1 = rk4_f(q, w, inertia, tq);
    let k2 = rk4_f(q + k1.q * (dt / 2.0), w + k1.w * (dt / 2.0), inertia, tq);
    let k3 = rk4_f(q + k2.q * (dt / 2.0), w + k2.w * (dt / 2.0), inertia, tq);
    let k4 = rk4_f(q + k3.q * dt, w + k3.w * dt, inertia, tq);
    let qn = quat_normalize(q + (k1.q + k2.q * 2.0 + k3.q * 2.0 + k4.q) * (dt / 6.0));
    let wn = w + (k1.w + 2.0 * k2.w + 2.0 * k3.w + k4.w) * (dt / 6.0);
    cl.pos = vec4<f32>(x, m);
    cl.vel = vec4<f32>(v, 0.0);
    cl.q = qn;
    cl.w_body = vec4<f32>(wn, 0.0);
    cl.w_world = vec4<f32>(quat_rotate(qn, wn), 0.0);
    clumps[c] = cl;
    let finite = is_finite3(x) && is_finite3(v) && is_finite3(wn) && is_finite3(qn.xyz)
        && is_finite3(vec3<f32>(qn.w));
    if (!finite || length(v) > MAX_SPEED) {
        atomicMax(&status[ST_BAD_CLUMP], c + 1u);
        atomicMax(&status[ST_BAD_KIND], select(2u, 1u, !finite));
        atomicMax(&status[ST_WORLDS + ST_PER_WORLD * info.x + 1u], select(2u, 1u, !finite));
    }
    if (place_spheres(c, cl, info)) {
        atomicOr(&world_flags[2u * info.x], 1u);
    }
}

@compute @workgroup_size(64)
fn pose(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = live_clump(gid);
    if (c == NO_SLOT) {
        return;
    }
    let info = clump_info[c];
    if (info.w == 0u) {
        return;
    }
    var cl = clumps[c];
    cl.w_world = vec4<f32>(quat_rotate(cl.q, cl.w_body.xyz), 0.0);
    clumps[c] = cl;
    _ = place_spheres(c, cl, info);
}
