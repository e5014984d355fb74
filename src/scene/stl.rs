//! Triangle meshes from STL files (ASCII and binary), for mesh walls (issue 16).
//!
//! An STL is a soup of triangles; its normals and winding are not trusted (mesh walls are
//! two-sided) and are ignored. Vertices written with the same coordinates are welded into
//! one, so that triangles know their shared edges and vertices: the contact rule of
//! [`crate::physics::triangle`] needs them to count a sphere on a shared edge once.
//!
//! Refused, with the file, the triangle (1-based, in file order) and the rule: an empty
//! file or one with no triangles, a binary file whose size does not match its triangle
//! count, an ASCII facet without three vertices, a coordinate that is not a finite number,
//! a degenerate triangle (area below 1e-12 of its longest edge squared: its normal is
//! undefined), more than [`MAX_TRIANGLES`] triangles, a file over
//! [`crate::util::limits::MESH_BYTES`].

pub use crate::physics::triangle::TriMesh;
use glam::Vec3;
use std::path::Path;

/// Most triangles a mesh may have (a wall of more is refused with its size: split or
/// decimate it).
pub const MAX_TRIANGLES: usize = 2_000_000;

/// Length unit of a file's coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Units {
    /// Metres.
    Metre,
    /// Millimetres (most CAD exports).
    Millimetre,
}

impl Units {
    /// Metres per file unit.
    pub fn scale(self) -> f64 {
        match self {
            Units::Metre => 1.0,
            Units::Millimetre => 1e-3,
        }
    }
}

/// Placement of a mesh in the scene: scaled about the file's origin, rotated about the x,
/// then y, then z axis (degrees, right-handed), then translated (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    /// Scale factor (after the units).
    pub scale: f64,
    /// Rotations about x, y and z, degrees, applied in that order.
    pub rotate_deg: [f64; 3],
    /// Translation, m.
    pub translate: [f64; 3],
}

impl Default for Transform {
    fn default() -> Self {
        Transform {
            scale: 1.0,
            rotate_deg: [0.0; 3],
            translate: [0.0; 3],
        }
    }
}

impl Transform {
    /// The placed point (m) of a file point `p` (file units `u`); in f64, rounded once.
    pub fn apply(&self, p: [f64; 3], u: Units) -> Vec3 {
        let s = u.scale() * self.scale;
        let mut v = [p[0] * s, p[1] * s, p[2] * s];
        for (axis, deg) in self.rotate_deg.iter().enumerate() {
            if *deg == 0.0 {
                continue;
            }
            let (sin, cos) = deg.to_radians().sin_cos();
            let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
            let (a, b) = (v[i], v[j]);
            v[i] = cos * a - sin * b;
            v[j] = sin * a + cos * b;
        }
        Vec3::new(
            (v[0] + self.translate[0]) as f32,
            (v[1] + self.translate[1]) as f32,
            (v[2] + self.translate[2]) as f32,
        )
    }
}

/// A mesh refused: the file, the triangle where one is to blame (1-based) and the rule.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}{}: {rule}", triangle.map(|t| format!(": triangle {t}")).unwrap_or_default())]
pub struct MeshError {
    /// The file.
    pub file: String,
    /// The triangle, 1-based in file order.
    pub triangle: Option<usize>,
    /// What is wrong.
    pub rule: String,
}

/// Read, place and check an STL file.
pub fn load(path: &Path, units: Units, place: &Transform) -> Result<TriMesh, MeshError> {
    let file = path.display().to_string();
    let bytes =
        crate::util::read_bounded(path, crate::util::limits::MESH_BYTES, "mesh").map_err(|e| {
            MeshError {
                file: file.clone(),
                triangle: None,
                rule: e.reason(),
            }
        })?;
    parse(&bytes, &file, units, place)
}

/// Parse STL `bytes` (named `file` in messages), place and check the triangles.
pub fn parse(
    bytes: &[u8],
    file: &str,
    units: Units,
    place: &Transform,
) -> Result<TriMesh, MeshError> {
    let err = |triangle: Option<usize>, rule: String| MeshError {
        file: file.to_string(),
        triangle,
        rule,
    };
    if bytes.is_empty() {
        return Err(err(None, "the file is empty".into()));
    }
    let soup = if is_binary(bytes) {
        binary(bytes).map_err(|(t, r)| err(t, r))?
    } else if bytes.trim_ascii_start().starts_with(b"solid") {
        ascii(bytes).map_err(|(t, r)| err(t, r))?
    } else {
        return Err(err(
            None,
            format!(
                "neither a binary STL (84 + 50 x triangles bytes; {} bytes) nor an ASCII one (starting with `solid`)",
                bytes.len()
            ),
        ));
    };
    if soup.is_empty() {
        return Err(err(None, "no triangles".into()));
    }
    if soup.len() > MAX_TRIANGLES {
        return Err(err(
            None,
            format!(
                "{} triangles, more than the {MAX_TRIANGLES} a mesh wall may have (decimate or split it)",
                soup.len()
            ),
        ));
    }
    let mut index: std::collections::HashMap<[u64; 3], u32> = std::collections::HashMap::new();
    let mut vertices = Vec::new();
    let mut triangles = Vec::with_capacity(soup.len());
    for (k, tri) in soup.iter().enumerate() {
        let mut ids = [0u32; 3];
        for (c, p) in tri.iter().enumerate() {
            if let Some(bad) = p.iter().find(|x| !x.is_finite()) {
                return Err(err(
                    Some(k + 1),
                    format!("vertex {} has a coordinate {bad}: must be finite", c + 1),
                ));
            }
            let key = p.map(|x| (x + 0.0).to_bits()); // + 0.0: -0 and 0 are one vertex
            ids[c] = *index.entry(key).or_insert_with(|| {
                vertices.push(place.apply(*p, units));
                (vertices.len() - 1) as u32
            });
        }
        let [a, b, c] = ids.map(|i| vertices[i as usize]);
        let longest = (b - a)
            .length_squared()
            .max((c - b).length_squared())
            .max((a - c).length_squared());
        let area2 = (b - a).cross(c - a).length();
        if ids[0] == ids[1]
            || ids[1] == ids[2]
            || ids[0] == ids[2]
            || area2.is_nan()
            || area2 <= 1e-12 * longest
        {
            return Err(err(
                Some(k + 1),
                format!(
                    "degenerate (corners {:?}, {:?}, {:?} m: area {:.3e} m^2, below 1e-12 of its longest edge squared), so its normal is undefined",
                    a.to_array(),
                    b.to_array(),
                    c.to_array(),
                    0.5 * area2
                ),
            ));
        }
        triangles.push(ids);
    }
    Ok(TriMesh {
        vertices,
        triangles,
    })
}

type Soup = Vec<[[f64; 3]; 3]>;

/// A binary STL: 80-byte header, u32 count, 50 bytes per triangle. Recognised by its size
/// (an ASCII keyword in the header, which some exporters write, does not decide).
fn is_binary(bytes: &[u8]) -> bool {
    bytes.len() >= 84 && {
        let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as u64;
        bytes.len() as u64 == 84 + 50 * n
    }
}

fn binary(bytes: &[u8]) -> Result<Soup, (Option<usize>, String)> {
    let n = u32::from_le_bytes(bytes[80..84].try_into().expect("4 bytes")) as usize;
    if n > MAX_TRIANGLES {
        return Err((
            None,
            format!(
                "{n} triangles, more than the {MAX_TRIANGLES} a mesh wall may have (decimate or split it)"
            ),
        ));
    }
    let f = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes")) as f64;
    Ok((0..n)
        .map(|k| {
            let o = 84 + 50 * k + 12; // after the normal
            [0, 1, 2].map(|v| [0, 1, 2].map(|c| f(o + 12 * v + 4 * c)))
        })
        .collect())
}

fn ascii(bytes: &[u8]) -> Result<Soup, (Option<usize>, String)> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| (None, format!("an ASCII STL that is not UTF-8 text ({e})")))?;
    let mut soup = Vec::new();
    let mut current: Option<Vec<[f64; 3]>> = None;
    for (line_no, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("facet") => {
                if current.is_some() {
                    return Err((
                        Some(soup.len() + 1),
                        format!("line {}: `facet` before `endfacet`", line_no + 1),
                    ));
                }
                current = Some(Vec::new());
            }
            Some("vertex") => {
                let Some(v) = current.as_mut() else {
                    return Err((
                        Some(soup.len() + 1),
                        format!("line {}: `vertex` outside a facet", line_no + 1),
                    ));
                };
                let mut p = [0.0f64; 3];
                for (c, slot) in p.iter_mut().enumerate() {
                    let w = words.next().ok_or_else(|| {
                        (
                            Some(soup.len() + 1),
                            format!("line {}: a vertex needs 3 coordinates", line_no + 1),
                        )
                    })?;
                    *slot = w.parse().map_err(|_| {
                        (
                            Some(soup.len() + 1),
                            format!(
                                "line {}: coordinate {} = {w:?} is not a number",
                                line_no + 1,
                                c + 1
                            ),
                        )
                    })?;
                }
                v.push(p);
            }
            Some("endfacet") => {
                let v = current.take().ok_or_else(|| {
                    (
                        Some(soup.len() + 1),
                        format!("line {}: `endfacet` without `facet`", line_no + 1),
                    )
                })?;
                if v.len() != 3 {
                    return Err((
                        Some(soup.len() + 1),
                        format!(
                            "line {}: a facet has {} vertices, not 3",
                            line_no + 1,
                            v.len()
                        ),
                    ));
                }
                soup.push([v[0], v[1], v[2]]);
                if soup.len() > MAX_TRIANGLES {
                    return Err((
                        None,
                        format!(
                            "more than the {MAX_TRIANGLES} triangles a mesh wall may have (decimate or split it)"
                        ),
                    ));
                }
            }
            _ => {} // solid, outer loop, endloop, endsolid, normals: nothing to keep
        }
    }
    if current.is_some() {
        return Err((Some(soup.len() + 1), "the file ends inside a facet".into()));
    }
    Ok(soup)
}

/// A closed tube with its axis on z, from z = 0 to `height` (m): `segments` flat facets
/// around (the inner bore a regular polygon whose vertices lie on `inner_radius`), wall
/// `thickness`, both rims closed; the lifting cylinder as a mesh.
pub fn tube(inner_radius: f64, thickness: f64, height: f64, segments: usize) -> Vec<[[f32; 3]; 3]> {
    let ro = inner_radius + thickness;
    let at = |r: f64, k: usize, z: f64| {
        let a = std::f64::consts::TAU * (k % segments) as f64 / segments as f64;
        [(r * a.cos()) as f32, (r * a.sin()) as f32, z as f32]
    };
    let mut tris = Vec::with_capacity(8 * segments);
    for k in 0..segments {
        let (i0, i1) = (at(inner_radius, k, 0.0), at(inner_radius, k + 1, 0.0));
        let (j0, j1) = (at(inner_radius, k, height), at(inner_radius, k + 1, height));
        let (o0, o1) = (at(ro, k, 0.0), at(ro, k + 1, 0.0));
        let (p0, p1) = (at(ro, k, height), at(ro, k + 1, height));
        tris.extend([
            [i0, i1, j1],
            [i0, j1, j0], // bore
            [o0, p1, o1],
            [o0, p0, p1], // outside
            [i0, o1, i1],
            [i0, o0, o1], // bottom rim
            [j0, j1, p1],
            [j0, p1, p0], // top rim
        ]);
    }
    tris
}

/// An STL file's bytes: binary (`binary = true`) or ASCII, of the given triangles (file
/// units); normals written as zero. For generated geometry and tests.
pub fn write(triangles: &[[[f32; 3]; 3]], binary: bool) -> Vec<u8> {
    if binary {
        let mut out = vec![0u8; 80];
        out[..20].copy_from_slice(b"gpudem binary STL   ");
        out.extend_from_slice(&(triangles.len() as u32).to_le_bytes());
        for t in triangles {
            out.extend_from_slice(&[0u8; 12]);
            for v in t {
                for c in v {
                    out.extend_from_slice(&c.to_le_bytes());
                }
            }
            out.extend_from_slice(&[0u8; 2]);
        }
        out
    } else {
        let mut s = String::from("solid gpudem\n");
        for t in triangles {
            s.push_str("  facet normal 0 0 0\n    outer loop\n");
            for v in t {
                s.push_str(&format!("      vertex {:e} {:e} {:e}\n", v[0], v[1], v[2]));
            }
            s.push_str("    endloop\n  endfacet\n");
        }
        s.push_str("endsolid gpudem\n");
        s.into_bytes()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles sharing an edge: the unit square in z = 0.
    fn square() -> Vec<[[f32; 3]; 3]> {
        vec![
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]],
            [[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
        ]
    }

    #[test]
    fn ascii_and_binary_give_the_same_welded_mesh() {
        for binary in [false, true] {
            let m = parse(
                &write(&square(), binary),
                "sq.stl",
                Units::Metre,
                &Transform::default(),
            )
            .unwrap();
            assert_eq!(
                m.vertices.len(),
                4,
                "binary {binary}: shared corners welded"
            );
            assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3]]);
            assert_eq!(m.vertices[2], Vec3::new(1.0, 1.0, 0.0));
        }
    }

    #[test]
    fn a_binary_header_starting_with_solid_is_still_binary() {
        let mut b = write(&square(), true);
        b[..5].copy_from_slice(b"solid");
        let m = parse(&b, "x.stl", Units::Metre, &Transform::default()).unwrap();
        assert_eq!(m.triangles.len(), 2);
    }

    #[test]
    fn units_and_the_transform_place_the_vertices() {
        let place = Transform {
            scale: 2.0,
            rotate_deg: [0.0, 0.0, 90.0],
            translate: [0.0, 0.0, 0.5],
        };
        let m = parse(
            &write(&square(), false),
            "sq.stl",
            Units::Millimetre,
            &place,
        )
        .unwrap();
        // (1, 0, 0) mm -> 2 mm -> rotated 90 deg about z to (0, 2 mm, 0) -> + 0.5 m in z.
        let v = m.vertices[1];
        assert!((v - Vec3::new(0.0, 2e-3, 0.5)).length() < 1e-7, "{v}");
    }

    #[test]
    fn bad_meshes_are_refused_with_the_triangle_and_the_rule() {
        let t = Transform::default();
        let m = Units::Metre;
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (Vec::new(), "sq.stl: the file is empty"),
            (b"solid x\nendsolid x\n".to_vec(), "sq.stl: no triangles"),
            (b"hello".to_vec(), "neither a binary STL"),
            (
                write(&[[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]], false),
                "sq.stl: triangle 1: degenerate",
            ),
            (
                {
                    let mut s = square();
                    s[1][2] = [f32::NAN, 1.0, 0.0];
                    write(&s, true)
                },
                "sq.stl: triangle 2: vertex 3 has a coordinate NaN",
            ),
            (
                b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\n"
                    .to_vec(),
                "triangle 1: line 7: a facet has 2 vertices, not 3",
            ),
            (
                b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 zero\n".to_vec(),
                "coordinate 3 = \"zero\" is not a number",
            ),
            (
                {
                    let mut b = write(&square(), true);
                    b.pop();
                    b
                },
                "neither a binary STL",
            ),
        ];
        for (bytes, want) in cases {
            let e = parse(&bytes, "sq.stl", m, &t).expect_err(want).to_string();
            assert!(e.contains(want), "want {want:?}, got {e:?}");
        }
    }
}
