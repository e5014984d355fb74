// Shared: sphere-wall geometry, a translation of wall_contacts() in src/cpu/dem.rs.
// Each wall has numbered faces (plane 1, cylinder 1, box 6: -x, +x, -y, +y, -z, +z), each
// with its own history slot.

struct WallHit {
    hit: bool,
    normal: vec3<f32>,   // unit, from the wall to the sphere
    overlap: f32,        // m
    point: vec3<f32>,    // contact point, m
    vel: vec3<f32>,      // wall velocity, m/s
}

fn wall_faces(w: Wall) -> u32 {
    let kind = u32(w.a.w);
    if (kind == 1u || kind == 2u) {
        return 1u;
    }
    if (kind == 3u) {
        return 6u;
    }
    return 0u;
}

fn wall_face(w: Wall, face: u32, c: vec3<f32>, r: f32, t: f32) -> WallHit {
    var out = WallHit(false, vec3<f32>(0.0), 0.0, vec3<f32>(0.0), vec3<f32>(0.0));
    let kind = u32(w.a.w);
    if (kind == 1u) {
        let normal = w.b.xyz;
        let d = dot(c - w.a.xyz, normal);
        if (d < r) {
            out = WallHit(true, normal, r - d, c - normal * d, vec3<f32>(0.0));
        }
    } else if (kind == 3u) {
        // Axis k = face / 2 as a unit vector (no dynamic component indexing: it spills
        // to memory on SIMD CPU drivers).
        let k = face / 2u;
        let e = vec3<f32>(select(0.0, 1.0, k == 0u), select(0.0, 1.0, k == 1u), select(0.0, 1.0, k == 2u));
        let ck = dot(c, e);
        if (face % 2u == 0u) {
            let lo = dot(w.a.xyz, e);
            let d = ck - lo;
            if (d < r) {
                out = WallHit(true, e, r - d, c + e * (lo - ck), vec3<f32>(0.0));
            }
        } else {
            let hi = dot(w.b.xyz, e);
            let d = hi - ck;
            if (d < r) {
                out = WallHit(true, -e, r - d, c + e * (hi - ck), vec3<f32>(0.0));
            }
        }
    } else if (kind == 2u) {
        let velocity = w.c.xyz;
        let start = w.c.w;
        let moved = velocity * max(t - start, 0.0);
        var vel = vec3<f32>(0.0);
        if (t >= start) {
            vel = velocity;
        }
        let ax = vec3<f32>(w.a.x, w.a.y, 0.0) + vec3<f32>(moved.x, moved.y, 0.0);
        let zb = w.a.z + moved.z;
        let rel = c - ax;
        let rho = sqrt(rel.x * rel.x + rel.y * rel.y);
        var radial = vec3<f32>(1.0, 0.0, 0.0);
        if (rho > 1e-12) {
            radial = vec3<f32>(rel.x / rho, rel.y / rho, 0.0);
        }
        let r0 = w.b.y;
        let r1 = w.b.y + w.b.z;
        let za = zb;
        let zt = zb + w.b.x;
        let qr = clamp(rho, r0, r1);
        let qz = clamp(c.z, za, zt);
        var n2: vec3<f32>;
        var dist: f32;
        if (qr == rho && qz == c.z) {
            // Centre inside the wall: out through the nearest face (first on ties).
            var d = rho - r0;
            n2 = vec3<f32>(0.0) - radial;
            if (r1 - rho < d) {
                d = r1 - rho;
                n2 = radial;
            }
            if (c.z - za < d) {
                d = c.z - za;
                n2 = vec3<f32>(0.0, 0.0, -1.0);
            }
            if (zt - c.z < d) {
                d = zt - c.z;
                n2 = vec3<f32>(0.0, 0.0, 1.0);
            }
            dist = -d;
        } else {
            let dr = rho - qr;
            let dz = c.z - qz;
            let len = sqrt(dr * dr + dz * dz);
            n2 = radial * (dr / len) + vec3<f32>(0.0, 0.0, 1.0) * (dz / len);
            dist = len;
        }
        if (dist < r) {
            out = WallHit(true, n2, r - dist, c - n2 * dist, vel);
        }
    }
    return out;
}
