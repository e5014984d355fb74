//! Mesh walls (issue 16): a triangle mesh placed in the world, fixed or in prescribed
//! rigid motion, with its triangles binned in a grid of its own (in the mesh's frame, so a
//! moving mesh is never binned again), and its contacts with a sphere.
//!
//! A sphere's contacts are found in the mesh's frame: its centre is carried back by the
//! inverse of the mesh's pose at that time, the triangles of the grid cells it reaches are
//! tested by [`crate::physics::triangle::sphere_contacts`], and each contact's normal and
//! point are carried forward again; the wall velocity at a contact point is the motion's
//! (v, or omega x (p - centre)).

use crate::physics::triangle::{MeshHit, Topology, TriMesh, sphere_contacts};
use glam::{Quat, Vec3};
use std::sync::Arc;

/// A mesh's prescribed rigid motion. Before `start` it is at rest where it was placed;
/// after `stop` at rest where the motion left it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MeshMotion {
    /// At rest.
    Fixed,
    /// Constant velocity, m/s, from `start` to `stop`, s.
    Translate {
        /// Velocity, m/s.
        velocity: Vec3,
        /// Start, s.
        start: f64,
        /// Stop, s.
        stop: f64,
    },
    /// Constant rotation about the line through `center` along unit `axis`, at `omega`
    /// rad/s (right-handed), from `start` to `stop`, s.
    Rotate {
        /// Unit axis.
        axis: Vec3,
        /// A point of the axis, m.
        center: Vec3,
        /// Angular speed, rad/s.
        omega: f32,
        /// Start, s.
        start: f64,
        /// Stop, s.
        stop: f64,
    },
}

impl MeshMotion {
    /// Time in motion up to `t`, s.
    fn moving_time(start: f64, stop: f64, t: f64) -> f32 {
        (t.min(stop) - start).max(0.0) as f32
    }

    /// Whether the motion runs at `t`.
    fn moving(start: f64, stop: f64, t: f64) -> bool {
        t >= start && t < stop
    }

    /// The pose at `t`: a placed point p is at `rotation * (p - pivot) + pivot + shift`.
    pub fn pose(&self, t: f64) -> (Quat, Vec3, Vec3) {
        match *self {
            MeshMotion::Fixed => (Quat::IDENTITY, Vec3::ZERO, Vec3::ZERO),
            MeshMotion::Translate {
                velocity,
                start,
                stop,
            } => (
                Quat::IDENTITY,
                Vec3::ZERO,
                velocity * Self::moving_time(start, stop, t),
            ),
            MeshMotion::Rotate {
                axis,
                center,
                omega,
                start,
                stop,
            } => (
                Quat::from_axis_angle(axis, omega * Self::moving_time(start, stop, t)),
                center,
                Vec3::ZERO,
            ),
        }
    }

    /// The wall's velocity at world point `p` at time `t`, m/s.
    pub fn velocity_at(&self, p: Vec3, t: f64) -> Vec3 {
        match *self {
            MeshMotion::Translate {
                velocity,
                start,
                stop,
            } if Self::moving(start, stop, t) => velocity,
            MeshMotion::Rotate {
                axis,
                center,
                omega,
                start,
                stop,
            } if Self::moving(start, stop, t) => (axis * omega).cross(p - center),
            _ => Vec3::ZERO,
        }
    }
}

/// Where a new contact of a sphere with triangle `tri` of `wall` takes its spring from:
/// the lowest-numbered other triangle sharing a corner with `tri` for which `has` holds
/// (on both engines: it had a spring with this sphere in the last step, has no contact
/// with it now, and no earlier new contact of the sphere took its spring). So a contact
/// that slides across an edge or a corner keeps its tangential history instead of
/// starting again at zero; the law projects the spring onto the new tangent plane.
pub fn spring_source(wall: &MeshWall, tri: u32, mut has: impl FnMut(u32) -> bool) -> Option<u32> {
    let corners = wall.mesh.triangles[tri as usize];
    let mut best: Option<u32> = None;
    for v in corners {
        for &o in wall.topo.vertex_holders(v) {
            if o != tri && best.is_none_or(|b| o < b) && has(o) {
                best = Some(o);
            }
        }
    }
    best
}

/// A mesh's pose at one time (see [`MeshMotion::pose`]): a placed point p is at
/// `rot * (p - pivot) + pivot + shift`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeshPose {
    /// Rotation.
    pub rot: Quat,
    /// Its inverse.
    pub inverse: Quat,
    /// Pivot of the rotation, m.
    pub pivot: Vec3,
    /// Translation, m.
    pub shift: Vec3,
    /// The time, s.
    pub t: f64,
}

/// A uniform grid of a mesh's triangles in its own frame: cell size `cell`, each triangle
/// listed in every cell its bounding box grown by `pad` (half a cell) touches. A query
/// that reaches no farther than `pad` then needs only the cell holding the centre, whose
/// list is ascending and has no repeats; a longer reach takes the cells of its box.
#[derive(Debug, Clone)]
pub struct TriGrid {
    /// Lower corner, m (mesh frame).
    pub lo: Vec3,
    /// Cell edge, m.
    pub cell: f32,
    /// How far beyond its bounding box a triangle is listed, m (half a cell).
    pub pad: f32,
    /// Cells along x, y, z.
    pub dims: [u32; 3],
    /// CSR: triangles of cell k are `items[start[k]..start[k + 1]]`, k = (z dims_y + y)
    /// dims_x + x.
    pub start: Vec<u32>,
    /// Triangle indices, ascending within each cell.
    pub items: Vec<u32>,
}

impl TriGrid {
    /// The grid of `mesh` with cells of about `cell` m (at most 2^21 cells: a larger mesh
    /// gets larger cells).
    pub fn new(mesh: &TriMesh, cell: f32) -> TriGrid {
        let mut cell = cell.max(1e-9);
        let (lo, dims) = loop {
            let pad = Vec3::splat(0.5 * cell);
            let (lo, hi) = mesh.bounds();
            let (lo, hi) = (lo - pad, hi + pad);
            let dims = ((hi - lo) / cell).ceil().as_uvec3().max(glam::UVec3::ONE);
            if u64::from(dims.x) * u64::from(dims.y) * u64::from(dims.z) <= 1 << 21 {
                break (lo, dims.to_array());
            }
            cell *= 1.5;
        };
        let pad = 0.5 * cell;
        let index = |p: Vec3| -> [u32; 3] {
            let g = ((p - lo) / cell).floor();
            [0, 1, 2].map(|k| (g[k].max(0.0) as u32).min(dims[k] - 1))
        };
        let n = (dims[0] * dims[1] * dims[2]) as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); n];
        for t in 0..mesh.triangles.len() {
            let k = mesh.corners(t);
            let (a, b) = (
                index(k[0].min(k[1]).min(k[2]) - pad),
                index(k[0].max(k[1]).max(k[2]) + pad),
            );
            for x in a[0]..=b[0] {
                for y in a[1]..=b[1] {
                    for z in a[2]..=b[2] {
                        lists[((z * dims[1] + y) * dims[0] + x) as usize].push(t as u32);
                    }
                }
            }
        }
        let mut start = Vec::with_capacity(n + 1);
        let mut items = Vec::new();
        start.push(0);
        for l in lists {
            items.extend(l);
            start.push(items.len() as u32);
        }
        TriGrid {
            lo,
            cell,
            pad,
            dims,
            start,
            items,
        }
    }

    /// Every triangle whose bounding box lies within `reach` of `c` (and perhaps others),
    /// ascending, once each, into `out`.
    fn near(&self, c: Vec3, reach: f32, out: &mut Vec<u32>) {
        out.clear();
        let hi_edge = self.lo
            + Vec3::new(
                self.dims[0] as f32,
                self.dims[1] as f32,
                self.dims[2] as f32,
            ) * self.cell;
        let cell_of = |k: [u32; 3]| ((k[2] * self.dims[1] + k[1]) * self.dims[0] + k[0]) as usize;
        let g = |p: Vec3, k: usize| -> u32 {
            ((((p[k] - self.lo[k]) / self.cell).floor()).max(0.0) as u32).min(self.dims[k] - 1)
        };
        if reach <= self.pad {
            // Within the pad, every triangle that close is listed in the centre's cell.
            if c.cmplt(self.lo).any() || c.cmpge(hi_edge).any() {
                return;
            }
            let k = cell_of([g(c, 0), g(c, 1), g(c, 2)]);
            out.extend_from_slice(&self.items[self.start[k] as usize..self.start[k + 1] as usize]);
            return;
        }
        if (c + reach).cmplt(self.lo).any() || (c - reach).cmpgt(hi_edge).any() {
            return;
        }
        let (a, b) = (c - reach, c + reach);
        for z in g(a, 2)..=g(b, 2) {
            for y in g(a, 1)..=g(b, 1) {
                for x in g(a, 0)..=g(b, 0) {
                    let k = cell_of([x, y, z]);
                    out.extend_from_slice(
                        &self.items[self.start[k] as usize..self.start[k + 1] as usize],
                    );
                }
            }
        }
        out.sort_unstable();
        out.dedup();
    }
}

/// A mesh wall: the placed mesh, its adjacency and grid, and its motion.
#[derive(Debug, Clone)]
pub struct MeshWall {
    /// Name (the config's), for messages.
    pub name: String,
    /// The placed mesh at t = 0, m.
    pub mesh: Arc<TriMesh>,
    topo: Arc<Topology>,
    grid: Arc<TriGrid>,
    /// How far beyond a sphere's radius a triangle must still be found: the feature snap's
    /// reach of the mesh's longest edge, m.
    snap_reach: f32,
    /// Its motion.
    pub motion: MeshMotion,
    /// The seed's contact parameters against it; None: the world's seed-wall pair (the
    /// rig's aluminium).
    pub pair: Option<crate::physics::contact::PairParams>,
    /// A compliant wall's yield force, N (0: rigid): the elastic normal force of a
    /// contact with it stops at this (`physics::contact::yielded_overlap`; the config's
    /// `geometry.meshes[k].yield_force`).
    pub yield_force: f32,
}

impl MeshWall {
    /// A mesh wall of the world's seed-wall material; the grid's cells are `cell` m (about
    /// the largest sphere's diameter).
    pub fn new(name: &str, mesh: TriMesh, motion: MeshMotion, cell: f32) -> MeshWall {
        let grid = TriGrid::new(&mesh, cell);
        let topo = Topology::of(&mesh);
        MeshWall {
            name: name.to_string(),
            snap_reach: topo.max_snap_reach(&mesh),
            topo: Arc::new(topo),
            mesh: Arc::new(mesh),
            grid: Arc::new(grid),
            motion,
            pair: None,
            yield_force: 0.0,
        }
    }

    /// The mesh's adjacency (edge and vertex holders).
    pub fn topology(&self) -> &Topology {
        &self.topo
    }

    /// The feature snap's reach of the mesh's longest edge, m: how far beyond a sphere's
    /// radius a triangle must still be found.
    pub fn snap_reach(&self) -> f32 {
        self.snap_reach
    }

    /// Triangles.
    pub fn triangles(&self) -> usize {
        self.mesh.triangles.len()
    }

    /// The vertices where the motion has put them at time `t`, s (m).
    pub fn posed_vertices(&self, t: f64) -> Vec<Vec3> {
        let (rot, pivot, shift) = self.motion.pose(t);
        self.mesh
            .vertices
            .iter()
            .map(|v| rot * (*v - pivot) + pivot + shift)
            .collect()
    }

    /// The contacts of the sphere (centre `c`, radius `r`, m) at time `t`, s, appended to
    /// `out`, in the world frame, with the wall's velocity at each contact point; `scratch`
    /// is reused between calls.
    pub fn contacts(
        &self,
        c: Vec3,
        r: f32,
        t: f64,
        scratch: &mut Vec<u32>,
        out: &mut Vec<(MeshHit, Vec3)>,
    ) {
        self.contacts_posed(&self.posed(t), c, r, scratch, out);
    }

    /// The mesh's pose and motion at time `t`, s, for [`MeshWall::contacts_posed`] (one
    /// per step serves every sphere).
    pub fn posed(&self, t: f64) -> MeshPose {
        let (rot, pivot, shift) = self.motion.pose(t);
        MeshPose {
            rot,
            inverse: rot.inverse(),
            pivot,
            shift,
            t,
        }
    }

    /// [`MeshWall::contacts`] with the pose already taken (`pose` from [`MeshWall::posed`]).
    pub fn contacts_posed(
        &self,
        pose: &MeshPose,
        c: Vec3,
        r: f32,
        scratch: &mut Vec<u32>,
        out: &mut Vec<(MeshHit, Vec3)>,
    ) {
        let MeshPose {
            rot,
            inverse,
            pivot,
            shift,
            t,
        } = *pose;
        let local = inverse * (c - pivot - shift) + pivot;
        // The reach covers the feature snap's neighbours (see sphere_contacts), and a
        // relative 1e-4 of rounding in the carried centre.
        self.grid
            .near(local, (r + self.snap_reach) * 1.0001, scratch);
        let mut hits = Vec::new();
        sphere_contacts(&self.mesh, &self.topo, scratch, local, r, &mut hits);
        for h in hits {
            let point = rot * (h.point - pivot) + pivot + shift;
            out.push((
                MeshHit {
                    normal: rot * h.normal,
                    point,
                    ..h
                },
                self.motion.velocity_at(point, t),
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plate(n: usize, size: f32) -> TriMesh {
        let mut tris = Vec::new();
        let h = size / n as f32;
        for i in 0..n {
            for j in 0..n {
                let p = |di: usize, dj: usize| {
                    [
                        (i + di) as f32 * h - size / 2.0,
                        (j + dj) as f32 * h - size / 2.0,
                        0.0,
                    ]
                };
                tris.push([p(0, 0), p(1, 0), p(1, 1)]);
                tris.push([p(0, 0), p(1, 1), p(0, 1)]);
            }
        }
        crate::scene::stl::parse(
            &crate::scene::stl::write(&tris, true),
            "plate",
            crate::scene::stl::Units::Metre,
            &Default::default(),
        )
        .unwrap()
    }

    /// A 20 mm cube [0, 0.02]^3 of 12 triangles (convex edges and corners: their
    /// contacts need every neighbour of the edge or corner found).
    fn cube() -> TriMesh {
        let c = |x: u8, y: u8, z: u8| [0.02 * x as f32, 0.02 * y as f32, 0.02 * z as f32];
        let quads = [
            [c(0, 0, 0), c(1, 0, 0), c(1, 1, 0), c(0, 1, 0)],
            [c(0, 0, 1), c(1, 0, 1), c(1, 1, 1), c(0, 1, 1)],
            [c(0, 0, 0), c(1, 0, 0), c(1, 0, 1), c(0, 0, 1)],
            [c(0, 1, 0), c(1, 1, 0), c(1, 1, 1), c(0, 1, 1)],
            [c(0, 0, 0), c(0, 1, 0), c(0, 1, 1), c(0, 0, 1)],
            [c(1, 0, 0), c(1, 1, 0), c(1, 1, 1), c(1, 0, 1)],
        ];
        let tris: Vec<[[f32; 3]; 3]> = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        crate::scene::stl::parse(
            &crate::scene::stl::write(&tris, true),
            "cube",
            crate::scene::stl::Units::Metre,
            &Default::default(),
        )
        .unwrap()
    }

    #[test]
    fn the_grid_finds_what_testing_every_triangle_finds() {
        // A plate, the same plate tilted (its triangles' boxes then fall across cell
        // boundaries in all three axes) and a cube; cells of 4 mm (pad 2 mm): radii of
        // 1-2 mm take the centre's cell alone, radii of 2-4 mm the box of cells around them.
        let flat = plate(20, 0.1);
        let place = crate::scene::stl::Transform {
            scale: 1.0,
            rotate_deg: [37.0, 23.0, 11.0],
            translate: [0.0013, -0.0007, 0.0029],
        };
        let tris: Vec<[[f32; 3]; 3]> = flat
            .triangles
            .iter()
            .map(|t| t.map(|i| flat.vertices[i as usize].to_array()))
            .collect();
        let tilted = crate::scene::stl::parse(
            &crate::scene::stl::write(&tris, true),
            "tilted",
            crate::scene::stl::Units::Metre,
            &place,
        )
        .unwrap();
        let mut touching = [0usize; 3];
        for (which, m) in [flat, tilted, cube()].into_iter().enumerate() {
            let topo = Topology::of(&m);
            let every: Vec<u32> = (0..m.triangles.len() as u32).collect();
            let wall = MeshWall::new("m", m.clone(), MeshMotion::Fixed, 0.004);
            let (lo, hi) = m.bounds();
            let mut scratch = Vec::new();
            for k in 0..2000 {
                let f = k as f32 / 2000.0;
                let s = Vec3::new((f * 37.0).sin(), (f * 23.0).cos(), (f * 11.0).sin());
                let c = (lo + hi) * 0.5 + (hi - lo + Vec3::splat(0.006)) * 0.5 * s;
                let r = 0.001 + 0.003 * ((k * 7919) % 2000) as f32 / 2000.0;
                let mut want = Vec::new();
                sphere_contacts(&m, &topo, &every, c, r, &mut want);
                let mut got = Vec::new();
                wall.contacts(c, r, 0.0, &mut scratch, &mut got);
                let got: Vec<MeshHit> = got.into_iter().map(|(h, _)| h).collect();
                assert_eq!(got, want, "mesh {which}: {c} r {r}");
                touching[which] += usize::from(!want.is_empty());
            }
        }
        // Measured: 1052, 73 and 1032 of 2000 (the tilted plate fills little of its box).
        assert!(
            touching.iter().all(|t| *t > 50),
            "too few touch: {touching:?}"
        );
    }

    #[test]
    fn a_rotating_mesh_is_met_where_its_pose_puts_it_moving_at_omega_x_r() {
        // A plate in z = 0 turned 90 deg about the x axis (through the origin) in 0.5 s:
        // at t = 0.5 s it is the plane y = 0, and a sphere at (0.01, -0.002, 0.02) touches
        // it at (0.01, 0, 0.02) with normal +y, the wall moving at omega x p there.
        let omega = std::f32::consts::PI;
        let wall = MeshWall::new(
            "p",
            plate(10, 0.1),
            MeshMotion::Rotate {
                axis: Vec3::X,
                center: Vec3::ZERO,
                omega,
                start: 0.0,
                stop: 0.5,
            },
            0.01,
        );
        let mut out = Vec::new();
        wall.contacts(
            Vec3::new(0.01, -0.002, 0.02),
            0.003,
            0.499_999,
            &mut Vec::new(),
            &mut out,
        );
        assert_eq!(out.len(), 1, "{out:?}");
        let (h, v) = out[0];
        assert!(
            (h.normal - Vec3::new(0.0, -1.0, 0.0)).length() < 1e-4,
            "{h:?}"
        );
        assert!(
            (h.point - Vec3::new(0.01, 0.0, 0.02)).length() < 1e-5,
            "{h:?}"
        );
        assert!((h.overlap - 0.001).abs() < 1e-5, "{h:?}");
        let want = Vec3::new(omega, 0.0, 0.0).cross(h.point);
        assert!((v - want).length() < 1e-5, "{v} vs {want}");
        // After the stop it rests: no velocity, same pose.
        out.clear();
        wall.contacts(
            Vec3::new(0.01, -0.002, 0.02),
            0.003,
            0.7,
            &mut Vec::new(),
            &mut out,
        );
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1, Vec3::ZERO);
    }
}
