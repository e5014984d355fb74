//! CPU mirrors of the neighbour-list stages. [`dem_neighbors`]: the lists `dem_bin` +
//! `dem_sort_cells` + `dem_neighbors` must produce, by brute force over every pair
//! (O(N^2): a test oracle, not an engine). Same rule as the shaders: sphere j is listed for
//! sphere i when they belong to different clumps of the same world and
//! |x_i - x_j| < r_i + r_j + skin. All arithmetic is f32, like the GPU (the same
//! `dot(d, d) >= cut * cut` test). The GPU lists the same partners in cell order (the
//! order is deterministic but not ascending); the mirror lists them in ascending id.
//! [`dem_sort_cells`]: the bucket sort, exactly.

/// One sphere as the list stages see it: position at the rebuild (m), radius (m), clump id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ListSphere {
    /// Position at the rebuild, m.
    pub pos: [f32; 3],
    /// Radius, m.
    pub radius: f32,
    /// Clump (body) id.
    pub clump: u32,
}

/// The neighbour list of every sphere of one world (world-local ids, ascending: compare
/// a GPU list after sorting it).
pub fn dem_neighbors(spheres: &[ListSphere], skin: f32) -> Vec<Vec<u32>> {
    spheres
        .iter()
        .enumerate()
        .map(|(i, a)| {
            spheres
                .iter()
                .enumerate()
                .filter(|&(j, b)| {
                    if j == i || b.clump == a.clump {
                        return false;
                    }
                    let d = [
                        a.pos[0] - b.pos[0],
                        a.pos[1] - b.pos[1],
                        a.pos[2] - b.pos[2],
                    ];
                    let cut = a.radius + b.radius + skin;
                    d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < cut * cut
                })
                .map(|(j, _)| j as u32)
                .collect()
        })
        .collect()
}

/// Mirror of `dem_sort_cells`: each bucket's sphere ids in ascending order.
pub fn dem_sort_cells(buckets: &mut [Vec<u32>]) {
    for b in buckets {
        b.sort_unstable();
    }
}
