//! Neighbour queries of a step, found once by sweep-and-prune rather than by scanning all
//! N·K UAV–target and N² UAV–UAV pairs: UAV–target pairs within a cutoff, bucketed by
//! target (sorted by UAV index inside a bucket, so sums keep a fixed order), and UAV–UAV
//! pairs within another cutoff.

use crate::physics::SweepAndPrune;

/// Up to this many bodies the pairs are found by a plain scan.
pub const BRUTE_FORCE_MAX: usize = 64;

/// A pair `(a, b, d²)`.
pub type Pair = (u32, u32, f64);

/// The pairs of one step (see the module doc).
#[derive(Debug, Clone, Default)]
pub struct Neighbours {
    sweep: SweepAndPrune,
    /// UAV–target pairs `(uav, target, d²)`, sorted by (target, uav).
    ut: Vec<Pair>,
    /// `ut[start[j]..start[j+1]]` are the pairs of target j.
    start: Vec<usize>,
    /// UAV–UAV pairs `(i, j, d²)` with i < j.
    uu: Vec<Pair>,
}

impl Neighbours {
    /// Gathers pairs among `pos` = `[UAVs (n) …, targets …]`, skipping inactive targets.
    pub fn gather(
        &mut self,
        pos: &[[f64; 2]],
        n: usize,
        active: &[bool],
        cutoff_ut: f64,
        cutoff_uu: f64,
    ) {
        let k = pos.len() - n;
        self.ut.clear();
        self.uu.clear();
        let (ut, uu) = (&mut self.ut, &mut self.uu);
        let (cut2, cuu2) = (cutoff_ut * cutoff_ut, cutoff_uu * cutoff_uu);
        if pos.len() <= BRUTE_FORCE_MAX {
            // Small worlds: a plain scan is faster than sorting, and yields the same pairs.
            let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
            for i in 0..n {
                for j in i + 1..n {
                    let d = d2(pos[i], pos[j]);
                    if d <= cuu2 {
                        uu.push((i as u32, j as u32, d));
                    }
                }
            }
            for t in 0..k {
                if !active[t] {
                    continue;
                }
                for i in 0..n {
                    let d = d2(pos[i], pos[n + t]);
                    if d <= cut2 {
                        ut.push((i as u32, t as u32, d));
                    }
                }
            }
        } else {
            self.sweep.for_each_pair(
                pos,
                cutoff_ut.max(cutoff_uu),
                |i| i < n || active[i - n],
                |i, j, _, _, d2| {
                    // i < j, so a mixed pair is always (uav, target).
                    if j < n {
                        if d2 <= cuu2 {
                            uu.push((i as u32, j as u32, d2));
                        }
                    } else if i < n && d2 <= cut2 {
                        ut.push((i as u32, (j - n) as u32, d2));
                    }
                },
            );
            self.ut.sort_unstable_by_key(|p| (p.1, p.0));
        }
        self.start.clear();
        self.start.resize(k + 1, 0);
        for p in &self.ut {
            self.start[p.1 as usize + 1] += 1;
        }
        for j in 0..k {
            self.start[j + 1] += self.start[j];
        }
    }

    /// UAV–target pairs of target `j`, sorted by UAV index.
    pub fn of_target(&self, j: usize) -> &[Pair] {
        &self.ut[self.start[j]..self.start[j + 1]]
    }

    /// All UAV–target pairs.
    pub fn uav_target(&self) -> &[Pair] {
        &self.ut
    }

    /// All UAV–UAV pairs.
    pub fn uav_uav(&self) -> &[Pair] {
        &self.uu
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type PairSets = (Vec<(u32, u32)>, Vec<(u32, u32)>);

    fn sets(nb: &Neighbours) -> PairSets {
        let mut uu: Vec<_> = nb.uav_uav().iter().map(|p| (p.0, p.1)).collect();
        uu.sort();
        let ut: Vec<_> = nb.uav_target().iter().map(|p| (p.0, p.1)).collect();
        (uu, ut)
    }

    #[test]
    fn sweep_and_scan_find_the_same_pairs() {
        // 100 UAVs + 40 targets (sweep path) vs the same scene split into a scan-sized copy
        // checked pair by pair.
        let mut s = 99u64;
        let mut r = || {
            s = crate::rng::mix_seed(s, 3);
            (s >> 11) as f64 / (1u64 << 53) as f64 * 8.0 - 4.0
        };
        let n = 100;
        let pos: Vec<[f64; 2]> = (0..140).map(|_| [r(), r()]).collect();
        let active: Vec<bool> = (0..40).map(|j| j % 5 != 0).collect();
        let mut nb = Neighbours::default();
        nb.gather(&pos, n, &active, 1.2, 0.9);
        let (uu, ut) = sets(&nb);
        let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
        let mut want_uu = vec![];
        for i in 0..n {
            for j in i + 1..n {
                if d2(pos[i], pos[j]) <= 0.81 {
                    want_uu.push((i as u32, j as u32));
                }
            }
        }
        let mut want_ut = vec![];
        for t in 0..40 {
            for i in 0..n {
                if active[t] && d2(pos[i], pos[n + t]) <= 1.44 {
                    want_ut.push((i as u32, t as u32));
                }
            }
        }
        assert_eq!(uu, want_uu);
        assert_eq!(ut, want_ut, "sorted by (target, uav)");
        for j in 0..40 {
            assert!(nb.of_target(j).iter().all(|p| p.1 as usize == j));
        }
    }
}
