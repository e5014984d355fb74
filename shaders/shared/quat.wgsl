// Shared: quaternion maths with glam's conventions (x, y, z, w storage, Hamilton product),
// written with glam's formulas so the CPU reference (src/cpu/dem.rs) and the shaders round alike.

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
        a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
        a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
    );
}

// Rotate v by the unit quaternion q (glam: v (w^2 - b.b) + b 2 (v.b) + (b x v) 2 w).
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let b = q.xyz;
    let w = q.w;
    return v * (w * w - dot(b, b)) + b * (dot(v, b) * 2.0) + cross(b, v) * (w * 2.0);
}

fn quat_normalize(q: vec4<f32>) -> vec4<f32> {
    return q * (1.0 / length(q));
}

fn quat_conj(q: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(-q.xyz, q.w);
}
