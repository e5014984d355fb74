//! Mesh walls in the shader's encoding (issue 16): one `u32` table, `mesh_data`, that
//! `shaders/shared/mesh.wgsl` reads. No wgpu here.
//!
//! The table starts with a header of [`MESH_HEADER_WORDS`] words per mesh of every world
//! (world w's headers from `WorldParams::mesh_base`, `n_meshes` of them), rewritten at
//! every upload because the host may change a motion (the lift of a mesh cylinder).
//! After the headers come each mesh's static part, written once at batch creation:
//! - its triangles, [`TRI_WORDS`] words each: corners a, b, c (9 f32, m, mesh frame at
//!   t = 0), the feature-snap distance `FEATURE_EPS` x longest edge and the snap reach
//!   2 `FEATURE_EPS` x longest edge (f32, m, computed here as `physics::triangle` does),
//!   the three vertex ids, then per edge k (corner k to k + 1) and per corner k the
//!   (offset, count) of the other triangles that hold it;
//! - those holder lists (mesh-local triangle ids, ascending);
//! - a grid of its own in the mesh frame ([`TriGrid`], CSR `start` then `items`) whose
//!   cells are wide enough that the cell holding a sphere's centre lists every triangle
//!   the sphere can reach (half a cell >= the largest radius plus the snap reach).
//!
//! Header words: 0 motion kind ([`MESH_FIXED`], [`MESH_TRANSLATE`], [`MESH_ROTATE`]);
//! 1-3 velocity (m/s) or unit axis; 4-6 centre of rotation (m); 7 omega (rad/s); 8 the
//! time in motion at the upload's world time t0, t0 - start (s, negative before the
//! start; computed in f64 as the CPU reference's pose is, so that a pose long after t = 0
//! keeps the CPU's digits), 9 the motion's span stop - start (s; [`NEVER`] for none);
//! 10-12 grid lower corner (m), 13 grid cell (m); 14-16
//! grid dims; 17 offset of the grid's `start`, 18 of its `items`, 19 of the triangles;
//! 20 the mesh's first triangle in its world's numbering (meshes in order, as the CPU
//! reference's history keys); 21 triangles; 22-25 the seed's pair against the mesh's
//! material (E* Pa, G* Pa, beta, mu_s), 26-27 (mu_r, cohesion energy density J/m^3), the
//! world's seed-wall pair where the mesh has none of its own; 28 the mesh's yield force
//! N (0: rigid; `MeshWall::yield_force`); 29-31 unused.

use super::layout::NEVER;
use crate::physics::contact::PairParams;
use crate::physics::triangle::{FEATURE_EPS, longest_edge};
use crate::state::{MeshMotion, MeshWall, TriGrid, World};

/// Words of a mesh header. WGSL twin: `MESH_HEADER` in `shaders/shared/mesh.wgsl`.
pub const MESH_HEADER_WORDS: usize = 32;
/// Words of a triangle record. WGSL twin: `TRI_WORDS`.
pub const TRI_WORDS: usize = 26;
/// Motion kinds in header word 0. WGSL twins: `MESH_FIXED`, `MESH_TRANSLATE`, `MESH_ROTATE`.
pub const MESH_FIXED: u32 = 0;
/// See [`MESH_FIXED`].
pub const MESH_TRANSLATE: u32 = 1;
/// See [`MESH_FIXED`].
pub const MESH_ROTATE: u32 = 2;
/// The shader's codes of where on a triangle a closest point lies (host:
/// [`crate::physics::triangle::Feature`]): the face; edge k as `FEAT_EDGE + k`; corner k
/// as `FEAT_VERTEX + k`. WGSL twins: `FEAT_FACE`, `FEAT_EDGE`, `FEAT_VERTEX`.
pub const FEAT_FACE: u32 = 0;
/// See [`FEAT_FACE`].
pub const FEAT_EDGE: u32 = 1;
/// See [`FEAT_FACE`].
pub const FEAT_VERTEX: u32 = 4;
/// New mesh contacts per sphere and step that may carry on a neighbour's spring on the
/// GPU (`state::mesh::spring_source`); more in one step is flagged, never guessed. WGSL
/// twin: `MESH_CLAIMS`.
pub const MESH_CLAIMS: u32 = 8;
/// Mesh spring keys are `n_spheres + triangle` (world numbering) stored as f32 in the
/// spring tables, exact below 2^24.
pub const MESH_KEY_LIMIT: u64 = 1 << 24;

/// Where one mesh's static part lies in the table, and its grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct MeshPlace {
    lo: [f32; 3],
    cell: f32,
    dims: [u32; 3],
    start: u32,
    items: u32,
    tris: u32,
    first_triangle: u32,
    triangles: u32,
}

/// The whole table and where each world's meshes are.
#[derive(Debug, Clone, Default)]
pub(super) struct MeshTable {
    /// The words (headers zero until [`MeshTable::headers`] fills them).
    pub(super) data: Vec<u32>,
    /// Per world: its meshes' places (header k at `base + k * MESH_HEADER_WORDS`).
    pub(super) places: Vec<Vec<MeshPlace>>,
    /// Per world: the word offset of its first header.
    pub(super) base: Vec<u32>,
}

fn f(x: f32) -> u32 {
    x.to_bits()
}

/// The half width of a GPU grid cell a sphere of radius up to `max_radius` needs on a
/// mesh of snap reach `snap`, m: its reach, with a relative 1e-2 for the rounding of the
/// centre carried into the mesh frame (the CPU reference takes 1e-4).
fn pad_for(max_radius: f32, snap: f32) -> f32 {
    (max_radius + snap) * 1.01
}

impl MeshTable {
    /// The table of every world's meshes. `key_base` is the batch's sphere slots (mesh
    /// spring keys start there).
    pub(super) fn new(
        worlds: &[World],
        max_radius: f32,
        key_base: u32,
    ) -> Result<MeshTable, String> {
        let headers: usize = worlds.iter().map(|w| w.meshes.len()).sum();
        let mut t = MeshTable {
            data: vec![0; headers * MESH_HEADER_WORDS],
            ..MeshTable::default()
        };
        let mut next_header = 0u32;
        for w in worlds {
            t.base.push(next_header);
            next_header += (w.meshes.len() * MESH_HEADER_WORDS) as u32;
            let mut first = 0u32;
            let mut places = Vec::new();
            for m in &w.meshes {
                places.push(t.push_mesh(m, max_radius, first)?);
                first += m.triangles() as u32;
            }
            if u64::from(key_base) + u64::from(first) >= MESH_KEY_LIMIT {
                return Err(format!(
                    "{} sphere slots and {first} mesh triangles in one world: the GPU keys mesh springs by slots + triangle as f32, exact below 2^24",
                    key_base
                ));
            }
            t.places.push(places);
        }
        Ok(t)
    }

    fn push_mesh(
        &mut self,
        m: &MeshWall,
        max_radius: f32,
        first: u32,
    ) -> Result<MeshPlace, String> {
        let mesh = &m.mesh;
        let topo = m.topology();
        let pad = pad_for(max_radius, m.snap_reach());
        let grid = TriGrid::new(mesh, 2.0 * pad);
        let n = mesh.triangles.len();
        let tris = self.data.len();
        self.data.resize(tris + n * TRI_WORDS, 0);
        // Holder lists after the triangles.
        for (k, tri) in mesh.triangles.iter().enumerate() {
            let c = mesh.corners(k);
            let l = longest_edge(c);
            let rec = tris + k * TRI_WORDS;
            for (i, p) in c.iter().enumerate() {
                for d in 0..3 {
                    self.data[rec + 3 * i + d] = f(p[d]);
                }
            }
            self.data[rec + 9] = f(FEATURE_EPS * l);
            self.data[rec + 10] = f(2.0 * FEATURE_EPS * l);
            for (i, v) in tri.iter().enumerate() {
                self.data[rec + 11 + i] = *v;
            }
            // The other holders of each edge (words 14-19), then of each corner (20-25).
            for e in 0..3 {
                let holders = topo.edge_holders(tri[e], tri[(e + 1) % 3]);
                self.push_holders(rec + 14 + 2 * e, holders, k as u32);
            }
            for (v, &id) in tri.iter().enumerate() {
                self.push_holders(rec + 20 + 2 * v, topo.vertex_holders(id), k as u32);
            }
        }
        let start = self.data.len() as u32;
        self.data.extend(&grid.start);
        let items = self.data.len() as u32;
        self.data.extend(&grid.items);
        if self.data.len() as u64 >= 1 << 32 {
            return Err(format!(
                "mesh `{}`: the GPU table would pass 2^32 words",
                m.name
            ));
        }
        debug_assert!(grid.pad >= pad);
        Ok(MeshPlace {
            lo: grid.lo.to_array(),
            cell: grid.cell,
            dims: grid.dims,
            start,
            items,
            tris: tris as u32,
            first_triangle: first,
            triangles: n as u32,
        })
    }

    /// Append the triangles of `holders` other than `own`, and write their (offset,
    /// count) at `at`.
    fn push_holders(&mut self, at: usize, holders: &[u32], own: u32) {
        let first = self.data.len();
        self.data.extend(holders.iter().filter(|o| **o != own));
        self.data[at] = first as u32;
        self.data[at + 1] = (self.data.len() - first) as u32;
    }

    /// The headers of world `wi` for its meshes' current motions at world time `t0`, s,
    /// and their pairs (`seed_wall` for a mesh of the world's wall material; `meshes`
    /// must be the ones the table was made from, in order).
    pub(super) fn headers(
        &self,
        wi: usize,
        meshes: &[MeshWall],
        t0: f64,
        seed_wall: &PairParams,
    ) -> Result<Vec<u32>, String> {
        let places = &self.places[wi];
        if meshes.len() != places.len()
            || meshes
                .iter()
                .zip(places)
                .any(|(m, p)| m.triangles() as u32 != p.triangles)
        {
            return Err(format!(
                "its mesh walls changed after the GPU batch was made ({} meshes then, {} now): the batch uploads mesh geometry once",
                places.len(),
                meshes.len()
            ));
        }
        let mut out = Vec::with_capacity(places.len() * MESH_HEADER_WORDS);
        for (m, p) in meshes.iter().zip(places) {
            let mut h = [0u32; MESH_HEADER_WORDS];
            // (t0 - start, stop - start) of a motion from `start` to `stop`.
            let times = |start: f64, stop: f64| -> (f32, f32) {
                if !start.is_finite() {
                    return (-NEVER, NEVER);
                }
                let span = stop - start;
                let since = t0 - start;
                (
                    since.clamp(-f64::from(NEVER), f64::from(NEVER)) as f32,
                    if span.is_finite() { span as f32 } else { NEVER },
                )
            };
            let (kind, v, c, omega, (since, span)) = match m.motion {
                MeshMotion::Fixed => (MESH_FIXED, [0.0; 3], [0.0; 3], 0.0, (-NEVER, NEVER)),
                MeshMotion::Translate {
                    velocity,
                    start,
                    stop,
                } => (
                    MESH_TRANSLATE,
                    velocity.to_array(),
                    [0.0; 3],
                    0.0,
                    times(start, stop),
                ),
                MeshMotion::Rotate {
                    axis,
                    center,
                    omega,
                    start,
                    stop,
                } => (
                    MESH_ROTATE,
                    axis.to_array(),
                    center.to_array(),
                    omega,
                    times(start, stop),
                ),
            };
            h[0] = kind;
            for d in 0..3 {
                h[1 + d] = f(v[d]);
                h[4 + d] = f(c[d]);
                h[10 + d] = f(p.lo[d]);
                h[14 + d] = p.dims[d];
            }
            h[7] = f(omega);
            h[8] = f(since);
            h[9] = f(span);
            h[13] = f(p.cell);
            h[17] = p.start;
            h[18] = p.items;
            h[19] = p.tris;
            h[20] = p.first_triangle;
            h[21] = p.triangles;
            let pair = m.pair.as_ref().unwrap_or(seed_wall);
            h[22] = f(pair.e_star);
            h[23] = f(pair.g_star);
            h[24] = f(pair.beta);
            h[25] = f(pair.mu_s);
            h[26] = f(pair.mu_r);
            h[27] = f(pair.cohesion);
            h[28] = f(m.yield_force);
            out.extend(h);
        }
        Ok(out)
    }
}
