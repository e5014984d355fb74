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
//! Spheres appended after the listed ones (a factory's new seeds) only add their own pairs
//! (`append`), so a filling rig does not rebuild the whole list at every insertion.
//!
//! The pairs a step evaluates, and their order (i ascending, then j ascending), do not
//! depend on the skin or on when the list was built: a result is a function of the state
//! alone (`the_result_does_not_depend_on_the_skin` checks it bitwise).

use crate::parallel::{SPHERES_PER_CHUNK, Threads};
use crate::state::CandidatePairs;
use glam::Vec3;

/// Relative margin on the build's cut-off: f32 rounding must never drop a pair that the
/// displacement bound says may touch before the next build.
const CUT_MARGIN: f32 = 1.0001;

/// A uniform grid of sphere indices, cells of edge `cell`, its cells hashed into a table
/// of buckets (a power of two, at least twice the spheres) filled by a counting sort: two
/// passes over the spheres and no allocation per cell, which matters because a pouring
/// scene rebuilds its list every 10-30 steps. Cells that share a bucket are listed
/// together; callers keep only the spheres within their cut-off, so a shared bucket
/// costs a few distance tests, never a pair.
struct Grid {
    cell: f32,
    mask: usize,
    /// Bucket b's spheres are `members[start[b]..start[b + 1]]`.
    start: Vec<u32>,
    members: Vec<u32>,
}

impl Grid {
    fn new(spheres: &[(Vec3, f32, u32)], cell: f32) -> Grid {
        let buckets = (2 * spheres.len()).next_power_of_two().max(64);
        let mut g = Grid {
            cell: cell.max(1e-6),
            mask: buckets - 1,
            start: vec![0; buckets + 1],
            members: vec![0; spheres.len()],
        };
        let bucket: Vec<u32> = spheres
            .iter()
            .map(|s| g.bucket(g.key(s.0)) as u32)
            .collect();
        for &b in &bucket {
            g.start[b as usize + 1] += 1;
        }
        for b in 0..buckets {
            g.start[b + 1] += g.start[b];
        }
        let mut fill = g.start[..buckets].to_vec();
        for (i, &b) in bucket.iter().enumerate() {
            g.members[fill[b as usize] as usize] = i as u32;
            fill[b as usize] += 1;
        }
        g
    }

    fn key(&self, p: Vec3) -> (i32, i32, i32) {
        (
            (p.x / self.cell).floor() as i32,
            (p.y / self.cell).floor() as i32,
            (p.z / self.cell).floor() as i32,
        )
    }

    /// The bucket of a cell (the usual spatial hash: three large primes, xor-ed).
    fn bucket(&self, (x, y, z): (i32, i32, i32)) -> usize {
        let h = (x as u32).wrapping_mul(73_856_093)
            ^ (y as u32).wrapping_mul(19_349_663)
            ^ (z as u32).wrapping_mul(83_492_791);
        h as usize & self.mask
    }

    /// Call `f(j)` for every sphere in the 27 cells around `p` (not in any order; with
    /// the other spheres of their buckets, and twice where two of the cells share a
    /// bucket: callers sort and dedup what they keep).
    fn around(&self, p: Vec3, mut f: impl FnMut(u32)) {
        let (kx, ky, kz) = self.key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let b = self.bucket((kx + dx, ky + dy, kz + dz));
                    let members = &self.members[self.start[b] as usize..self.start[b + 1] as usize];
                    members.iter().for_each(|&j| f(j));
                }
            }
        }
    }
}

/// Whether spheres `a` and `b` are candidates: other bodies, closer than their radii plus
/// `reach` (times the rounding margin).
fn near(a: (Vec3, f32, u32), b: (Vec3, f32, u32), reach: f32) -> bool {
    let cut = (a.1 + b.1 + reach) * CUT_MARGIN;
    a.2 != b.2 && (a.0 - b.0).length_squared() < cut * cut
}

/// How the list stands against the current spheres.
enum Standing {
    /// Valid as it is.
    Valid,
    /// Valid for its spheres, and more spheres were appended after them (a factory's).
    Grown,
    /// To be rebuilt.
    Stale,
}

impl CandidatePairs {
    /// Bring the list up to date with `spheres` (centre, radius, body): a full build (skin
    /// `skin_fraction` times the largest radius) where it is stale, the new spheres' pairs
    /// added where spheres were only appended; true if it changed.
    pub fn refresh(&mut self, spheres: &[(Vec3, f32, u32)]) -> bool {
        let moved = self.moved(0, spheres);
        self.refresh_moved(spheres, moved, &Threads::default())
    }

    /// [`CandidatePairs::refresh`] on `threads` (the same list for every thread count),
    /// where the caller has already found whether a listed sphere has moved
    /// ([`CandidatePairs::moved`] over all of them, in any parts: the world does it in its
    /// pass over the bodies).
    pub fn refresh_moved(
        &mut self,
        spheres: &[(Vec3, f32, u32)],
        moved: bool,
        threads: &Threads,
    ) -> bool {
        match self.standing(spheres, moved) {
            Standing::Valid => false,
            Standing::Grown => {
                self.append(spheres);
                true
            }
            Standing::Stale => {
                let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
                self.build_on(spheres, self.skin_fraction * max_r, threads);
                true
            }
        }
    }

    /// Whether a sphere of `part` (the spheres from index `first` on, as they are now)
    /// differs from the one listed at its index in radius or body, or has moved more than
    /// half the skin from where it was listed (spheres past the listed ones: no).
    pub fn moved(&self, first: usize, part: &[(Vec3, f32, u32)]) -> bool {
        let half = self.skin * 0.5;
        let listed = self.built.get(first..).unwrap_or(&[]);
        part.iter().zip(listed).any(|(now, then)| {
            now.1 != then.1 || now.2 != then.2 || (now.0 - then.0).length_squared() > half * half
        })
    }

    /// The partners j > i of sphere `i`, ascending.
    pub fn partners(&self, i: usize) -> &[u32] {
        &self.partners[self.start[i] as usize..self.start[i + 1] as usize]
    }

    fn standing(&self, spheres: &[(Vec3, f32, u32)], moved: bool) -> Standing {
        if spheres.len() < self.built.len() || self.start.len() != self.built.len() + 1 {
            return Standing::Stale;
        }
        match (moved, spheres.len() > self.built.len()) {
            (true, _) => Standing::Stale,
            (false, true) => Standing::Grown,
            (false, false) => Standing::Valid,
        }
    }

    /// Build the list for `spheres` with the given skin, m.
    pub fn build(&mut self, spheres: &[(Vec3, f32, u32)], skin: f32) {
        self.build_on(spheres, skin, &Threads::default())
    }

    /// [`CandidatePairs::build`] on `threads`: each chunk of spheres lists its partners
    /// on its own, and the chunks are joined in order (the same list for every count).
    pub fn build_on(&mut self, spheres: &[(Vec3, f32, u32)], skin: f32, threads: &Threads) {
        let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
        let grid = Grid::new(spheres, 2.0 * max_r + skin);
        // Per chunk: its spheres' partner counts and the partners themselves.
        let mut chunks: Vec<(Vec<u32>, Vec<u32>)> =
            vec![Default::default(); spheres.len().div_ceil(SPHERES_PER_CHUNK)];
        threads.for_each_slot(&mut chunks, |c, (counts, partners)| {
            let first = c * SPHERES_PER_CHUNK;
            let mut mine = Vec::new();
            for (i, &si) in spheres
                .iter()
                .enumerate()
                .skip(first)
                .take(SPHERES_PER_CHUNK)
            {
                mine.clear();
                grid.around(si.0, |j| {
                    if j as usize > i && near(si, spheres[j as usize], skin) {
                        mine.push(j);
                    }
                });
                mine.sort_unstable();
                mine.dedup();
                partners.extend_from_slice(&mine);
                counts.push(mine.len() as u32);
            }
        });
        self.start.clear();
        self.partners.clear();
        self.start.push(0);
        for (counts, partners) in &chunks {
            self.partners.extend_from_slice(partners);
            for &k in counts {
                let last = *self.start.last().expect("start begins with 0");
                self.start.push(last + k);
            }
        }
        self.built = spheres.to_vec();
        self.skin = skin;
        self.builds += 1;
    }

    /// Add the pairs of the spheres appended after `built` (its spheres unchanged and
    /// within half the skin of where they were). A listed sphere i may already have moved
    /// d_i <= skin/2 and may move up to skin/2 more from its reference, a new sphere k up
    /// to skin/2 from where it is now, so a pair with a new sphere is listed within
    /// r_i + r_k + 1.5 skin: an unlisted one cannot close that gap before the next build.
    fn append(&mut self, spheres: &[(Vec3, f32, u32)]) {
        let old = self.built.len();
        let reach = 1.5 * self.skin;
        let max_r = spheres.iter().map(|s| s.1).fold(0.0f32, f32::max);
        let grid = Grid::new(spheres, 2.0 * max_r + reach);
        // added[i]: new partners k of sphere i, found in ascending k, all beyond i's old ones.
        let mut added: Vec<Vec<u32>> = vec![Vec::new(); spheres.len()];
        for (k, &sk) in spheres.iter().enumerate().skip(old) {
            grid.around(sk.0, |j| {
                if (j as usize) < k && near(sk, spheres[j as usize], reach) {
                    added[j as usize].push(k as u32);
                }
            });
        }
        let mut start = Vec::with_capacity(spheres.len() + 1);
        let mut partners = Vec::with_capacity(self.partners.len());
        start.push(0);
        for (i, extra) in added.iter_mut().enumerate() {
            if i < old {
                partners.extend_from_slice(self.partners(i));
            }
            extra.sort_unstable();
            extra.dedup();
            partners.extend_from_slice(extra);
            start.push(partners.len() as u32);
        }
        self.start = start;
        self.partners = partners;
        self.built.extend_from_slice(&spheres[old..]);
        self.appends += 1;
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

    /// Check `c`'s list against a brute force over all pairs of `s`: ascending and unique,
    /// every pair of different bodies within r_i + r_j + reach(i, j) listed, none beyond
    /// that cut times `CUT_MARGIN`. Returns the pairs within the cut.
    fn check_against_brute_force(
        c: &CandidatePairs,
        s: &[(Vec3, f32, u32)],
        reach: impl Fn(usize, usize) -> f32,
        label: &str,
    ) -> usize {
        let got: Vec<(u32, u32)> = (0..s.len())
            .flat_map(|i| c.partners(i).iter().map(move |&j| (i as u32, j)))
            .collect();
        let mut sorted = got.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(got, sorted, "ascending and unique: {label}");
        let mut within = 0;
        for i in 0..s.len() {
            for j in i + 1..s.len() {
                let cut = s[i].1 + s[j].1 + reach(i, j);
                let dist = (s[i].0 - s[j].0).length();
                let listed = got.binary_search(&(i as u32, j as u32)).is_ok();
                let other = s[i].2 != s[j].2;
                if other && dist < cut {
                    within += 1;
                    assert!(listed, "{label}: ({i}, {j}) missing");
                } else if listed {
                    assert!(
                        other && dist < cut * CUT_MARGIN,
                        "{label}: ({i}, {j}) listed at {dist} > {cut}"
                    );
                }
            }
        }
        within
    }

    /// A build holds every pair of different bodies within r_i + r_j + skin and none
    /// beyond, each once with i < j, partners ascending; 5 seeds, two skins.
    #[test]
    fn the_list_is_the_brute_force_pair_set() {
        for seed in 0..5 {
            for skin in [0.0f32, 0.6e-3] {
                let s = cloud(seed, 600);
                let mut c = CandidatePairs::default();
                c.build(&s, skin);
                let label = format!("seed {seed}, skin {skin}");
                let within = check_against_brute_force(&c, &s, |_, _| skin, &label);
                assert!(within > 50, "the cloud must have pairs: {within}");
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

    /// Spheres appended to a valid list (nothing moved) are added, not rebuilt: the pairs
    /// of the old spheres among themselves are the build's (within r_i + r_j + skin), a
    /// pair with a new sphere is listed within r_i + r_k + 1.5 skin; 3 seeds.
    #[test]
    fn appended_spheres_add_their_own_pairs() {
        for seed in 0..3 {
            let all = cloud(seed, 700);
            let old = 500;
            let mut c = CandidatePairs {
                skin_fraction: 0.4,
                ..CandidatePairs::default()
            };
            assert!(c.refresh(&all[..old]));
            assert!(c.refresh(&all));
            assert_eq!((c.builds, c.appends), (1, 1), "seed {seed}");
            let skin = c.skin;
            let reach = |_: usize, j: usize| if j < old { skin } else { 1.5 * skin };
            check_against_brute_force(&c, &all, reach, &format!("seed {seed}"));
        }
    }
}
