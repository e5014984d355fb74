// Shared: sphere contacts with mesh walls, a translation of
// physics::triangle::{closest_point, sphere_contacts} and state::mesh::MeshWall::contacts
// (the CPU reference's), over the table `mesh_data` (layout: src/gpu/dem/mesh.rs).
// A sphere's centre is carried into the mesh's frame by the inverse of the mesh's pose,
// the triangles listed in the grid cell holding it are tested (that cell lists every
// triangle within the largest radius plus the snap reach), and each contact is kept by
// the CPU reference's rule: a face point always; an edge or vertex point only where every
// triangle holding that edge or vertex finds its closest point there, taken once, by the
// lowest-numbered holder within the radius.

const MESH_HEADER: u32 = 32u;  // words per mesh header (host: MESH_HEADER_WORDS)
const TRI_WORDS: u32 = 26u;    // words per triangle record (host: TRI_WORDS)
const MESH_FIXED: u32 = 0u;
const MESH_TRANSLATE: u32 = 1u;
const MESH_ROTATE: u32 = 2u;
const MESH_CLAIMS: u32 = 8u;   // new contacts per sphere and step that carry on a spring (host: MESH_CLAIMS)
// Features: 0 face, 1 + k edge k (corner k to k + 1), 4 + k corner k
// (host: physics::triangle::Feature).
const FEAT_FACE: u32 = 0u;
const FEAT_EDGE: u32 = 1u;
const FEAT_VERTEX: u32 = 4u;

fn md_f(k: u32) -> f32 {
    return bitcast<f32>(mesh_data[k]);
}

fn md_v3(k: u32) -> vec3<f32> {
    return vec3<f32>(md_f(k), md_f(k + 1u), md_f(k + 2u));
}

struct MeshPose {
    rot: vec4<f32>,    // quaternion (x, y, z, w)
    pivot: vec3<f32>,  // m
    shift: vec3<f32>,  // m
}

// The time of the mesh of header `h` in its motion, `since` s after the upload: (t0 +
// since) - start, from the host's t0 - start (header word 8), s.
fn mesh_elapsed(h: u32, since: f32) -> f32 {
    return md_f(h + 8u) + since;
}

// The pose of the mesh of header `h`, `since` s after the upload (MeshMotion::pose): a
// placed point p is at rot (p - pivot) + pivot + shift.
fn mesh_pose(h: u32, since: f32) -> MeshPose {
    let kind = mesh_data[h];
    let moving = clamp(mesh_elapsed(h, since), 0.0, md_f(h + 9u));
    if (kind == MESH_TRANSLATE) {
        return MeshPose(vec4<f32>(0.0, 0.0, 0.0, 1.0), vec3<f32>(0.0), md_v3(h + 1u) * moving);
    }
    if (kind == MESH_ROTATE) {
        let half = md_f(h + 7u) * moving * 0.5;
        let s = sin(half);
        return MeshPose(vec4<f32>(md_v3(h + 1u) * s, cos(half)), md_v3(h + 4u), vec3<f32>(0.0));
    }
    return MeshPose(vec4<f32>(0.0, 0.0, 0.0, 1.0), vec3<f32>(0.0), vec3<f32>(0.0));
}

// The wall's velocity at world point p, `since` s after the upload
// (MeshMotion::velocity_at), m/s.
fn mesh_velocity(h: u32, p: vec3<f32>, since: f32) -> vec3<f32> {
    let kind = mesh_data[h];
    let e = mesh_elapsed(h, since);
    if (e < 0.0 || e >= md_f(h + 9u)) {
        return vec3<f32>(0.0);
    }
    if (kind == MESH_TRANSLATE) {
        return md_v3(h + 1u);
    }
    if (kind == MESH_ROTATE) {
        return cross(md_v3(h + 1u) * md_f(h + 7u), p - md_v3(h + 4u));
    }
    return vec3<f32>(0.0);
}

struct Closest {
    q: vec3<f32>,
    feature: u32,
}

// The closest point of triangle (a, b, c) to p and its feature (Ericson 5.1.5, as
// physics::triangle::closest_point).
fn tri_closest(p: vec3<f32>, a: vec3<f32>, b: vec3<f32>, c: vec3<f32>) -> Closest {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if (d1 <= 0.0 && d2 <= 0.0) {
        return Closest(a, FEAT_VERTEX);
    }
    let bp = p - b;
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if (d3 >= 0.0 && d4 <= d3) {
        return Closest(b, FEAT_VERTEX + 1u);
    }
    let vc = d1 * d4 - d3 * d2;
    if (vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0) {
        let v = d1 / (d1 - d3);
        return Closest(a + ab * v, FEAT_EDGE);
    }
    let cp = p - c;
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if (d6 >= 0.0 && d5 <= d6) {
        return Closest(c, FEAT_VERTEX + 2u);
    }
    let vb = d5 * d2 - d1 * d6;
    if (vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0) {
        let w = d2 / (d2 - d6);
        return Closest(a + ac * w, FEAT_EDGE + 2u);
    }
    let va = d3 * d6 - d5 * d4;
    if (va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0) {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return Closest(b + (c - b) * w, FEAT_EDGE + 1u);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    return Closest(a + ab * v + ac * w, FEAT_FACE);
}

fn edge_within(q: vec3<f32>, a: vec3<f32>, b: vec3<f32>, eps: f32) -> bool {
    let ab = b - a;
    let s = clamp(dot(q - a, ab) / dot(ab, ab), 0.0, 1.0);
    return length(q - (a + ab * s)) <= eps;
}

// A triangle as one sphere sees it: whether it is near (its snap-grown bounds meet the
// sphere's box and its closest point lies within the radius plus its snap reach), the
// closest point, the snapped feature and the squared distance.
struct TriNear {
    near: bool,
    q: vec3<f32>,
    feature: u32,
    d2: f32,
}

fn tri_near(rec: u32, c: vec3<f32>, r: f32) -> TriNear {
    var out = TriNear(false, vec3<f32>(0.0), 0u, 0.0);
    let a = md_v3(rec);
    let b = md_v3(rec + 3u);
    let cc = md_v3(rec + 6u);
    let eps = md_f(rec + 9u);
    let snap = md_f(rec + 10u);
    let lo = min(min(a, b), cc) - vec3<f32>(snap);
    let hi = max(max(a, b), cc) + vec3<f32>(snap);
    if (any(c + vec3<f32>(r) < lo) || any(c - vec3<f32>(r) > hi)) {
        return out;
    }
    let cl = tri_closest(c, a, b, cc);
    let reach = r + snap;
    let d = c - cl.q;
    let d2 = dot(d, d);
    if (d2 >= reach * reach) {
        return out;
    }
    // The snap (physics::triangle::snapped): a corner within eps, then an edge.
    var f = cl.feature;
    if (length(cl.q - a) <= eps) {
        f = FEAT_VERTEX;
    } else if (length(cl.q - b) <= eps) {
        f = FEAT_VERTEX + 1u;
    } else if (length(cl.q - cc) <= eps) {
        f = FEAT_VERTEX + 2u;
    } else if (f == FEAT_FACE) {
        if (edge_within(cl.q, a, b, eps)) {
            f = FEAT_EDGE;
        } else if (edge_within(cl.q, b, cc, eps)) {
            f = FEAT_EDGE + 1u;
        } else if (edge_within(cl.q, cc, a, eps)) {
            f = FEAT_EDGE + 2u;
        }
    }
    out = TriNear(true, cl.q, f, d2);
    return out;
}

// The sorted vertex ids of edge k of the triangle at `rec`, as (lo, hi).
fn tri_edge_key(rec: u32, k: u32) -> vec2<u32> {
    let u = mesh_data[rec + 11u + k];
    let v = mesh_data[rec + 11u + (k + 1u) % 3u];
    return vec2<u32>(min(u, v), max(u, v));
}

// Whether triangle t's edge or vertex contact (feature `f`) is genuine and t's to take:
// every other holder of it finds its closest point on the same edge or vertex, and none
// with a lower number is within the radius (that one takes it).
fn feature_is_mine(tris: u32, t: u32, f: u32, c: vec3<f32>, r: f32) -> bool {
    if (f == FEAT_FACE) {
        return true;
    }
    let rec = tris + t * TRI_WORDS;
    var list: u32;
    var key = vec2<u32>(0u);
    var vid = 0u;
    if (f < FEAT_VERTEX) {
        let k = f - FEAT_EDGE;
        list = rec + 14u + 2u * k;
        key = tri_edge_key(rec, k);
    } else {
        let k = f - FEAT_VERTEX;
        list = rec + 20u + 2u * k;
        vid = mesh_data[rec + 11u + k];
    }
    let off = mesh_data[list];
    let cnt = mesh_data[list + 1u];
    for (var n = 0u; n < cnt; n++) {
        let o = mesh_data[off + n];
        let orec = tris + o * TRI_WORDS;
        let m = tri_near(orec, c, r);
        if (!m.near) {
            return false;
        }
        if (f < FEAT_VERTEX) {
            if (m.feature < FEAT_EDGE || m.feature >= FEAT_VERTEX) {
                return false;
            }
            if (any(tri_edge_key(orec, m.feature - FEAT_EDGE) != key)) {
                return false;
            }
        } else {
            if (m.feature < FEAT_VERTEX || mesh_data[orec + 11u + m.feature - FEAT_VERTEX] != vid) {
                return false;
            }
        }
        if (o < t && m.d2 < r * r) {
            return false;
        }
    }
    return true;
}
