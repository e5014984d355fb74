//! The CPU reference's candidate pairs: a Verlet list, so that a step visits the pairs of
//! spheres that may touch instead of every sphere in 27 grid cells around each sphere.
//!
//! Built from a uniform grid (cells of 2 r_max + skin, the 27 around each sphere): every
//! pair of spheres of different bodies closer than r_i + r_j + skin, each once as (i, j)
//! with i < j, stored per sphere i with its partners j in ascending order. It stays valid
//! while no sphere has moved more than skin / 2 since it was built (two spheres then
//! approach by at most the skin), and is rebuilt at the first step where one has, or where
//! the spheres themselves changed (count, radius or body of any sphere).
//!
//! The pairs a step evaluates, and their order (i ascending, then j ascending), do not
//! depend on the skin or on when the list was built: a result is a function of the state
//! alone (`the_result_does_not_depend_on_the_skin` checks it bitwise).

use crate::state::{CandidatePairs, IntMap};
use glam::Vec3;

/// Relative margin on the build's cut-off: f32 rounding must never drop a pair that the
/// displacement bound says may touch before the next build.
const CUT_MARGIN: f32 = 1.0001;

impl CandidatePairs {
    /// Rebuild the list if `spheres` (centre, radius, body) left it stale, with a skin of
    /// `skin_fraction` times the largest radius; true if rebuilt.
    pub fn refresh(&mut self, spheres: &[(Vec3, f32, u32)]) -> bool {
        if !self.stale(spheres) {
            return false;
        }
        let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
        self.build(spheres, self.skin_fraction * max_r);
        true
    }

    /// The partners j > i of sphere `i`, ascending.
    pub fn partners(&self, i: usize) -> &[u32] {
        &self.partners[self.start[i] as usize..self.start[i + 1] as usize]
    }

    fn stale(&self, spheres: &[(Vec3, f32, u32)]) -> bool {
        if spheres.len() != self.built.len() || self.start.len() != spheres.len() + 1 {
            return true;
        }
        let half = self.skin * 0.5;
        spheres.iter().zip(&self.built).any(|(now, then)| {
            now.1 != then.1 || now.2 != then.2 || (now.0 - then.0).length_squared() > half * half
        })
    }

    /// Build the list for `spheres` with the given skin, m.
    pub fn build(&mut self, spheres: &[(Vec3, f32, u32)], skin: f32) {
        let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
        let cell = (2.0 * max_r + skin).max(1e-6);
        let key = |p: Vec3| {
            (
                (p.x / cell).floor() as i32,
                (p.y / cell).floor() as i32,
                (p.z / cell).floor() as i32,
            )
        };
        let mut cells: IntMap<(i32, i32, i32), Vec<u32>> = IntMap::default();
        for (i, s) in spheres.iter().enumerate() {
            cells.entry(key(s.0)).or_default().push(i as u32);
        }
        self.start.clear();
        self.partners.clear();
        self.start.push(0);
        let mut mine = Vec::new();
        for (i, &(pi, ri, bi)) in spheres.iter().enumerate() {
            mine.clear();
            let (kx, ky, kz) = key(pi);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dz in -1..=1 {
                        let Some(members) = cells.get(&(kx + dx, ky + dy, kz + dz)) else {
                            continue;
                        };
                        for &j in members {
                            let (pj, rj, bj) = spheres[j as usize];
                            let cut = (ri + rj + skin) * CUT_MARGIN;
                            if j as usize > i && bj != bi && (pi - pj).length_squared() < cut * cut
                            {
                                mine.push(j);
                            }
                        }
                    }
                }
            }
            mine.sort_unstable();
            self.partners.extend_from_slice(&mine);
            self.start.push(self.partners.len() as u32);
        }
        self.built = spheres.to_vec();
        self.skin = skin;
        self.builds += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// Random spheres in a box, 4 per body (bodies do not list their own spheres).
    fn cloud(seed: u64, n: usize) -> Vec<(Vec3, f32, u32)> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        (0..n)
            .map(|k| {
                let p = Vec3::new(
                    rng.random_range(0.0..0.03),
                    rng.random_range(0.0..0.03),
                    rng.random_range(0.0..0.03),
                );
                (p, rng.random_range(0.8e-3..2.2e-3), (k / 4) as u32)
            })
            .collect()
    }

    /// The list holds every pair of different bodies within r_i + r_j + skin (brute force
    /// over all pairs) and no pair beyond that cut times `CUT_MARGIN`, each once with
    /// i < j, partners ascending; 5 seeds, two skins.
    #[test]
    fn the_list_is_the_brute_force_pair_set() {
        for seed in 0..5 {
            for skin in [0.0f32, 0.6e-3] {
                let s = cloud(seed, 600);
                let mut c = CandidatePairs::default();
                c.build(&s, skin);
                let got: Vec<(u32, u32)> = (0..s.len())
                    .flat_map(|i| c.partners(i).iter().map(move |&j| (i as u32, j)))
                    .collect();
                let mut sorted = got.clone();
                sorted.sort_unstable();
                sorted.dedup();
                assert_eq!(got, sorted, "ascending and unique: seed {seed}");
                let mut want = 0;
                for i in 0..s.len() {
                    for j in i + 1..s.len() {
                        let cut = s[i].1 + s[j].1 + skin;
                        let dist = (s[i].0 - s[j].0).length();
                        let listed = got.binary_search(&(i as u32, j as u32)).is_ok();
                        if s[i].2 != s[j].2 && dist < cut {
                            want += 1;
                            assert!(listed, "seed {seed}, skin {skin}: ({i}, {j}) missing");
                        } else if listed {
                            assert!(
                                s[i].2 != s[j].2 && dist < cut * CUT_MARGIN,
                                "seed {seed}, skin {skin}: ({i}, {j}) listed at {dist} > {cut}"
                            );
                        }
                    }
                }
                assert!(want > 50, "the cloud must have pairs: {want}");
            }
        }
    }

    /// Stale after a move beyond half the skin, or a changed sphere; not before.
    #[test]
    fn a_move_beyond_half_the_skin_or_a_changed_sphere_rebuilds() {
        let mut s = cloud(7, 200);
        let mut c = CandidatePairs::default();
        assert!(c.refresh(&s));
        assert!(!c.refresh(&s));
        let half = c.skin * 0.5;
        s[17].0.x += 0.9 * half;
        assert!(!c.refresh(&s), "within half the skin: kept");
        s[17].0.x += 0.2 * half;
        assert!(c.refresh(&s), "beyond half the skin: rebuilt");
        s[3].1 *= 1.01;
        assert!(c.refresh(&s), "a radius changed");
        s.pop();
        assert!(c.refresh(&s), "a sphere removed");
        assert_eq!(c.builds, 4);
    }
}
