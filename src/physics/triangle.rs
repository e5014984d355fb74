//! Sphere-triangle contact for mesh walls (issue 16): the closest point of a triangle, and
//! the contacts of a sphere with a mesh, each counted once.
//!
//! Triangles are two-sided (an STL's winding is not trusted): the normal of a contact
//! points from the closest point of the mesh to the sphere's centre.
//!
//! A sphere that overlaps several triangles of one flat or convex region touches the
//! surface once; in a concave region (a valley, an inside corner) it may touch it several
//! times. The contacts are the local minima of the distance from the centre to the
//! surface, found feature by feature:
//! - a point inside a triangle (the face's own region) is always a contact;
//! - a point on an edge is one only if every triangle holding that edge finds its closest
//!   point on the same edge (else a neighbour's face is nearer, or as near, and holds it);
//! - a vertex is one only if every triangle holding it finds its closest point there.
//!
//! Each edge and vertex contact is taken once however many triangles share it. A closest
//! point within [`FEATURE_EPS`] of the triangle's size from an edge or corner is read as
//! on it, so that neighbours agree where rounding would make one say "face" and the other
//! "edge". The rule is exact for convex surfaces (one contact: tested on a triangulated
//! cube from random positions) and for a flat plane however it is triangulated.

use glam::Vec3;

/// An indexed triangle mesh: welded vertices (m) and triangles as vertex indices (read
/// from STL by `scene::stl`).
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Vertices, m.
    pub vertices: Vec<Vec3>,
    /// Triangles: indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// The corners of triangle `t`, m.
    pub fn corners(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize])
    }

    /// Axis-aligned bounds (lower, upper corner), m.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.vertices.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), v| (lo.min(*v), hi.max(*v)),
        )
    }
}

/// The part of a triangle a closest point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Feature {
    /// Inside the triangle.
    Face,
    /// On edge k, from corner k to corner (k + 1) mod 3.
    Edge(u8),
    /// At corner k.
    Vertex(u8),
}

/// Relative distance (of the triangle's longest edge) within which a closest point is read
/// as on an edge or a corner.
pub const FEATURE_EPS: f32 = 1e-5;

/// The closest point of triangle (a, b, c) to `p` and the feature it lies on (Ericson,
/// Real-Time Collision Detection, 5.1.5: Voronoi regions by barycentric tests).
pub fn closest_point(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> (Vec3, Feature) {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Feature::Vertex(0));
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Feature::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, Feature::Edge(0));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Feature::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, Feature::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, Feature::Edge(1));
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    (a + ab * v + ac * w, Feature::Face)
}

/// The feature of `q` (a point of triangle `t`) with [`FEATURE_EPS`]: a corner within it
/// first, then an edge within it, else what [`closest_point`] said.
fn snapped(q: Vec3, t: [Vec3; 3], f: Feature) -> Feature {
    let eps = FEATURE_EPS * longest_edge(t);
    if let Some(k) = (0..3).find(|&k| (q - t[k]).length() <= eps) {
        return Feature::Vertex(k as u8);
    }
    if let Feature::Face = f {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            let ab = b - a;
            let s = ((q - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
            if (q - (a + ab * s)).length() <= eps {
                return Feature::Edge(k as u8);
            }
        }
    }
    f
}

/// The longest edge of a triangle, m.
pub fn longest_edge(t: [Vec3; 3]) -> f32 {
    (t[1] - t[0])
        .length()
        .max((t[2] - t[1]).length())
        .max((t[0] - t[2]).length())
}

/// Which triangles hold each edge (by its sorted vertex pair) and each vertex, and each
/// triangle's bounds grown by its snap reach (a cheap test before the closest point).
#[derive(Debug, Clone, Default)]
pub struct Topology {
    edges: rustc_hash::FxHashMap<(u32, u32), Vec<u32>>,
    vertices: rustc_hash::FxHashMap<u32, Vec<u32>>,
    /// Per triangle: lower and upper corner, grown by 2 FEATURE_EPS x its longest edge.
    bounds: Vec<(Vec3, Vec3)>,
}

impl Topology {
    /// The adjacency and bounds of `mesh`.
    pub fn of(mesh: &TriMesh) -> Topology {
        let mut t = Topology::default();
        for (k, tri) in mesh.triangles.iter().enumerate() {
            for e in 0..3 {
                t.edges.entry(edge_key(tri, e)).or_default().push(k as u32);
                t.vertices.entry(tri[e]).or_default().push(k as u32);
            }
            let c = mesh.corners(k);
            let grow = Vec3::splat(2.0 * FEATURE_EPS * longest_edge(c));
            t.bounds.push((
                c[0].min(c[1]).min(c[2]) - grow,
                c[0].max(c[1]).max(c[2]) + grow,
            ));
        }
        t
    }

    /// The triangles holding the edge from vertex `u` to vertex `v` (either order),
    /// ascending.
    pub fn edge_holders(&self, u: u32, v: u32) -> &[u32] {
        self.edges
            .get(&(u.min(v), u.max(v)))
            .map_or(&[], Vec::as_slice)
    }

    /// The triangles holding vertex `v`, ascending.
    pub fn vertex_holders(&self, v: u32) -> &[u32] {
        self.vertices.get(&v).map_or(&[], Vec::as_slice)
    }

    /// The largest snap reach of any triangle, m (2 FEATURE_EPS x the longest edge).
    pub fn max_snap_reach(&self, mesh: &TriMesh) -> f32 {
        (0..mesh.triangles.len())
            .map(|k| 2.0 * FEATURE_EPS * longest_edge(mesh.corners(k)))
            .fold(0.0, f32::max)
    }
}

fn edge_key(tri: &[u32; 3], e: usize) -> (u32, u32) {
    let (u, v) = (tri[e], tri[(e + 1) % 3]);
    (u.min(v), u.max(v))
}

/// One sphere-mesh contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshHit {
    /// A triangle the contact lies on (the lowest-numbered one of a shared edge or
    /// vertex): the key of its tangential history.
    pub triangle: u32,
    /// Where on it.
    pub feature: Feature,
    /// Unit normal from the mesh to the sphere's centre.
    pub normal: Vec3,
    /// Overlap, m (radius minus distance).
    pub overlap: f32,
    /// Closest point of the mesh, m.
    pub point: Vec3,
}

/// The contacts of the sphere (centre `c`, radius `r`, m) with `mesh`, by the rule of the
/// module doc, appended to `out` in ascending triangle order. `candidates` must hold every
/// triangle closer than `r` + 2 [`FEATURE_EPS`] x its longest edge to `c` (more is fine:
/// the others are tested and dropped).
pub fn sphere_contacts(
    mesh: &TriMesh,
    topo: &Topology,
    candidates: &[u32],
    c: Vec3,
    r: f32,
    out: &mut Vec<MeshHit>,
) {
    // Each triangle's closest point and feature, for the triangles within r and those
    // just beyond (by the snap distance): a neighbour the snap puts on a shared edge
    // must be there to agree, even when it lies a rounding error farther than r. Kept
    // in ascending triangle order (looked up by binary search); most calls find none
    // past the bounds test and allocate nothing.
    let mut near: Vec<(u32, Vec3, Feature)> = Vec::new();
    let mut sorted = true;
    for &t in candidates {
        let (lo, hi) = topo.bounds[t as usize];
        if (c + r).cmplt(lo).any() || (c - r).cmpgt(hi).any() {
            continue;
        }
        let corners = mesh.corners(t as usize);
        let (q, f) = closest_point(c, corners[0], corners[1], corners[2]);
        let reach = r + 2.0 * FEATURE_EPS * longest_edge(corners);
        if (c - q).length_squared() < reach * reach {
            sorted &= near.last().is_none_or(|l| l.0 < t);
            near.push((t, q, snapped(q, corners, f)));
        }
    }
    if near.is_empty() {
        return;
    }
    if !sorted {
        near.sort_unstable_by_key(|n| n.0);
        near.dedup_by_key(|n| n.0);
    }
    let feature_of = |o: u32| {
        near.binary_search_by_key(&o, |n| n.0)
            .ok()
            .map(|i| near[i].2)
    };
    let mut taken_edges: Vec<(u32, u32)> = Vec::new();
    let mut taken_vertices: Vec<u32> = Vec::new();
    for &(t, q, f) in near.iter().filter(|n| (c - n.1).length_squared() < r * r) {
        let tri = &mesh.triangles[t as usize];
        let genuine = match f {
            Feature::Face => true,
            Feature::Edge(e) => {
                let key = edge_key(tri, e as usize);
                !taken_edges.contains(&key)
                    && topo.edges[&key].iter().all(|o| match feature_of(*o) {
                        Some(Feature::Edge(k)) => {
                            edge_key(&mesh.triangles[*o as usize], k as usize) == key
                        }
                        _ => false,
                    })
                    && {
                        taken_edges.push(key);
                        true
                    }
            }
            Feature::Vertex(k) => {
                let v = tri[k as usize];
                !taken_vertices.contains(&v)
                    && topo.vertices[&v].iter().all(|o| match feature_of(*o) {
                        Some(Feature::Vertex(j)) => mesh.triangles[*o as usize][j as usize] == v,
                        _ => false,
                    })
                    && {
                        taken_vertices.push(v);
                        true
                    }
            }
        };
        if !genuine {
            continue;
        }
        let d = c - q;
        let dist = d.length();
        let normal = if dist > 1e-12 * r.max(1e-30) {
            d / dist
        } else {
            // The centre on the surface: the face normal (either side).
            let k = mesh.corners(t as usize);
            (k[1] - k[0]).cross(k[2] - k[0]).normalize()
        };
        out.push(MeshHit {
            triangle: t,
            feature: f,
            normal,
            overlap: r - dist,
            point: q,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn mesh(tris: &[[[f32; 3]; 3]]) -> TriMesh {
        crate::scene::stl::parse(
            &crate::scene::stl::write(tris, true),
            "test",
            crate::scene::stl::Units::Metre,
            &Default::default(),
        )
        .unwrap()
    }

    fn all(m: &TriMesh) -> Vec<u32> {
        (0..m.triangles.len() as u32).collect()
    }

    fn contacts(m: &TriMesh, c: Vec3, r: f32) -> Vec<MeshHit> {
        let mut out = Vec::new();
        sphere_contacts(m, &Topology::of(m), &all(m), c, r, &mut out);
        out
    }

    /// The exact distance from `p` to the mesh, by dense sampling of no triangle: the
    /// minimum over triangles of the closest point (checked against sampling below).
    fn distance(m: &TriMesh, p: Vec3) -> f32 {
        (0..m.triangles.len())
            .map(|t| {
                let k = m.corners(t);
                (p - closest_point(p, k[0], k[1], k[2]).0).length()
            })
            .fold(f32::INFINITY, f32::min)
    }

    #[test]
    fn the_closest_point_is_no_farther_than_any_sampled_point_of_the_triangle() {
        for seed in 0..20u64 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            let mut v = || Vec3::new(rng.random(), rng.random(), rng.random()) * 2.0 - 1.0;
            let (a, b, c) = (v(), v(), v());
            for _ in 0..50 {
                let p = v() * 2.0;
                let (q, _) = closest_point(p, a, b, c);
                let d = (p - q).length();
                // q lies on the triangle: its barycentric weights are in [0, 1].
                let n = (b - a).cross(c - a);
                assert!(
                    (q - a).dot(n).abs() < 1e-4 * n.length(),
                    "seed {seed}: off plane"
                );
                let mut best = f32::INFINITY;
                for i in 0..=40 {
                    for j in 0..=(40 - i) {
                        let (s, t) = (i as f32 / 40.0, j as f32 / 40.0);
                        best = best.min((p - (a + (b - a) * s + (c - a) * t)).length());
                    }
                }
                // Sampling on a 1/40 lattice can only be farther (f32 rounding: 1e-5).
                assert!(d <= best + 1e-5, "seed {seed}: {d} > sampled {best}");
            }
        }
    }

    /// A flat square of n x n cells, each cut into two triangles along alternating
    /// diagonals (so that vertices have 4 and 8 triangles around them).
    fn plane(n: usize) -> TriMesh {
        let mut tris = Vec::new();
        for i in 0..n {
            for j in 0..n {
                let p = |di: usize, dj: usize| [(i + di) as f32, (j + dj) as f32, 0.0];
                if (i + j) % 2 == 0 {
                    tris.push([p(0, 0), p(1, 0), p(1, 1)]);
                    tris.push([p(0, 0), p(1, 1), p(0, 1)]);
                } else {
                    tris.push([p(0, 0), p(1, 0), p(0, 1)]);
                    tris.push([p(1, 0), p(1, 1), p(0, 1)]);
                }
            }
        }
        mesh(&tris)
    }

    #[test]
    fn a_sphere_on_a_triangulated_plane_touches_it_once_wherever_it_is() {
        let m = plane(4);
        let r = 0.7f32;
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let mut spots: Vec<(f32, f32)> = (0..400)
            .map(|_| (rng.random_range(1.0..3.0), rng.random_range(1.0..3.0)))
            .collect();
        // Exactly over edges, diagonals and vertices of valence 4 and 8.
        spots.extend([
            (2.0, 2.0),
            (1.0, 2.0),
            (1.5, 1.5),
            (2.0, 1.5),
            (1.5, 2.0),
            (1.25, 1.25),
        ]);
        for (x, y) in spots {
            for h in [0.3f32, -0.45] {
                let hits = contacts(&m, Vec3::new(x, y, h), r);
                assert_eq!(hits.len(), 1, "({x}, {y}, {h}): {hits:?}");
                let hit = hits[0];
                assert!((hit.overlap - (r - h.abs())).abs() < 1e-5, "{hit:?}");
                assert!(
                    (hit.normal - Vec3::new(0.0, 0.0, h.signum())).length() < 1e-4,
                    "{hit:?}"
                );
            }
        }
    }

    #[test]
    fn a_tilted_plane_is_touched_once_over_its_edges_and_corners_too() {
        // Rounded coordinates (a plane tilted about two axes) make neighbouring
        // triangles disagree by an ulp on which of them holds a point over an edge or
        // corner; the feature snap makes them agree, and the sphere touches once.
        let tris: Vec<[[f32; 3]; 3]> = plane(4)
            .triangles
            .iter()
            .map(|t| t.map(|i| plane(4).vertices[i as usize].to_array()))
            .collect();
        let place = crate::scene::stl::Transform {
            scale: 0.013,
            rotate_deg: [37.0, 23.0, 11.0],
            translate: [0.1, -0.2, 0.3],
        };
        let m = crate::scene::stl::parse(
            &crate::scene::stl::write(&tris, false),
            "tilted",
            crate::scene::stl::Units::Metre,
            &place,
        )
        .unwrap();
        let k = m.corners(0);
        let n = (k[1] - k[0]).cross(k[2] - k[0]).normalize();
        let r = 0.005f32;
        let mut lost = 0;
        for i in 2..=6 {
            for j in 2..=6 {
                // Grid points, edge midpoints and cell centres (0.5 steps) of the inner cells.
                let (x, y) = (i as f64 * 0.5, j as f64 * 0.5);
                let on = place.apply([x, y, 0.0], crate::scene::stl::Units::Metre);
                for h in [0.002f32, -0.003] {
                    let hits = contacts(&m, on + n * h, r);
                    if hits.len() != 1 {
                        lost += 1;
                        eprintln!("({x}, {y}, {h}): {hits:?}");
                        continue;
                    }
                    assert!((hits[0].overlap - (r - h.abs())).abs() < 2e-7, "{hits:?}");
                }
            }
        }
        assert_eq!(lost, 0, "positions with other than one contact");
    }

    /// A cube [0, 1]^3 of 12 triangles, each face cut along a diagonal.
    fn cube() -> TriMesh {
        let c = |x: u8, y: u8, z: u8| [x as f32, y as f32, z as f32];
        let quads = [
            [c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0)],
            [c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)],
            [c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)],
            [c(0, 1, 0), c(1, 1, 0), c(1, 1, 1), c(0, 1, 1)],
            [c(0, 0, 0), c(0, 1, 0), c(0, 1, 1), c(0, 0, 1)],
            [c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1)],
        ];
        let mut tris = Vec::new();
        for q in quads {
            tris.push([q[0], q[1], q[2]]);
            tris.push([q[0], q[2], q[3]]);
        }
        mesh(&tris)
    }

    #[test]
    fn a_sphere_outside_a_convex_mesh_touches_it_once_at_the_exact_distance() {
        // The distance to a convex body has one local minimum: one contact whenever the
        // sphere overlaps it, near faces, edges and corners alike.
        let m = cube();
        let r = 0.3f32;
        let mut checked = 0;
        for seed in 0..5u64 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
            for _ in 0..2000 {
                let p = Vec3::new(rng.random(), rng.random(), rng.random()) * 1.6 - 0.3;
                let inside = p.cmpge(Vec3::ZERO).all() && p.cmple(Vec3::ONE).all();
                let d = distance(&m, p);
                if inside || d >= r {
                    continue;
                }
                let hits = contacts(&m, p, r);
                assert_eq!(hits.len(), 1, "seed {seed}, {p}: {hits:?}");
                assert!((hits[0].overlap - (r - d)).abs() < 1e-6, "{p}: {hits:?}");
                checked += 1;
            }
        }
        assert!(checked > 2000, "only {checked} positions near the cube");
        // Exactly over a corner and over an edge's midpoint.
        for p in [
            Vec3::splat(1.1),
            Vec3::new(0.5, 1.1, 1.1),
            Vec3::new(1.1, 1.1, 0.5),
        ] {
            assert_eq!(contacts(&m, p, r).len(), 1, "{p}");
        }
    }

    #[test]
    fn a_sphere_in_a_valley_touches_both_sides_and_on_a_ridge_once() {
        // Two planes meeting at x = 0 with slopes +-30 deg, each of 2 triangles, as a
        // valley (z = |x| tan 30) and as a ridge (z = -|x| tan 30).
        let t = 30f32.to_radians().tan();
        let v = |sign: f32| {
            let z = sign * t;
            mesh(&[
                [[-1.0, -1.0, z], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]],
                [[-1.0, -1.0, z], [0.0, 1.0, 0.0], [-1.0, 1.0, z]],
                [[0.0, -1.0, 0.0], [1.0, -1.0, z], [1.0, 1.0, z]],
                [[0.0, -1.0, 0.0], [1.0, 1.0, z], [0.0, 1.0, 0.0]],
            ])
        };
        let r = 0.2f32;
        // Valley: a sphere resting on both flanks, centre above the fold at height h.
        let h = 0.2f32;
        let plane_d = h * 30f32.to_radians().cos(); // distance to each flank
        let hits = contacts(&v(1.0), Vec3::new(0.0, 0.1, h), r);
        assert_eq!(hits.len(), 2, "{hits:?}");
        for hit in &hits {
            assert!((hit.overlap - (r - plane_d)).abs() < 1e-5, "{hit:?}");
        }
        // Ridge: above the fold the only contact is the fold line, straight below.
        let hits = contacts(&v(-1.0), Vec3::new(0.0, 0.1, 0.15), r);
        assert_eq!(hits.len(), 1, "{hits:?}");
        assert!((hits[0].overlap - 0.05).abs() < 1e-5, "{:?}", hits[0]);
        assert!(matches!(hits[0].feature, Feature::Edge(_)), "{:?}", hits[0]);
    }
}
