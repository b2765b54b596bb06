//! Balanced partitions of the UAVs into as many groups as there are active targets (spec A28,
//! A30): the subtask groups of HCCL's global cognition and TCD.
//!
//! A partition is balanced when group sizes are ⌊N/K⌋ or ⌈N/K⌉. Groups are unlabelled. HCCL
//! picks, per time step, the balanced partition with the smallest within-group sum of squared
//! distances of the local cognition means: by exact enumeration while the count is small
//! (10 for 6 UAVs in 2 groups, 280 for 9 in 3, 126 for 9 in 2), by a balanced k-means beyond
//! [`EXACT_LIMIT`] partitions.

/// Above this many balanced partitions the exact search gives way to balanced k-means.
pub const EXACT_LIMIT: usize = 20_000;

/// Every balanced partition of `n` items into `k` unlabelled groups, as a group label per
/// item (labels in order of first appearance, so each partition appears once).
pub fn balanced_partitions(n: usize, k: usize) -> Vec<Vec<u8>> {
    let k = k.clamp(1, n.max(1));
    let small = n / k;
    let n_big = n % k; // groups of size small + 1
    let mut out = Vec::new();
    let mut labels = vec![0u8; n];
    let mut sizes = vec![0usize; k];
    fn rec(
        i: usize,
        used: usize,
        labels: &mut [u8],
        sizes: &mut [usize],
        small: usize,
        n_big: usize,
        out: &mut Vec<Vec<u8>>,
    ) {
        let (n, k) = (labels.len(), sizes.len());
        if i == n {
            let big = sizes.iter().filter(|&&s| s == small + 1).count();
            if used == k && big == n_big {
                out.push(labels.to_vec());
            }
            return;
        }
        // Item i joins an open group or opens the next one (canonical labelling).
        for g in 0..(used + 1).min(k) {
            let cap = small + 1;
            if sizes[g] >= cap {
                continue;
            }
            // Never let more groups grow beyond `small` than there are big slots.
            let big_now = sizes.iter().filter(|&&s| s == small + 1).count();
            if sizes[g] == small && big_now >= n_big {
                continue;
            }
            // The remaining items must still fill every group to at least `small`.
            sizes[g] += 1;
            labels[i] = g as u8;
            let opened = used.max(g + 1);
            let deficit: usize = sizes
                .iter()
                .map(|&s| small.saturating_sub(s))
                .sum::<usize>();
            if deficit < n - i {
                rec(i + 1, opened, labels, sizes, small, n_big, out);
            }
            sizes[g] -= 1;
        }
    }
    rec(0, 0, &mut labels, &mut sizes, small, n_big, &mut out);
    out
}

/// How many balanced partitions [`balanced_partitions`] would list (without listing them).
pub fn count_balanced(n: usize, k: usize) -> usize {
    let k = k.clamp(1, n.max(1));
    let (small, n_big) = (n / k, n % k);
    // Multinomial n! / (Π sizes!) / (k_small! k_big!) for unlabelled groups of equal size.
    let fact = |m: usize| (1..=m).map(|x| x as f64).product::<f64>();
    let labelled =
        fact(n) / (fact(small).powi((k - n_big) as i32) * fact(small + 1).powi(n_big as i32));
    (labelled / (fact(k - n_big) * fact(n_big))).round() as usize
}

/// The groups for one time step: for each item, the label of its group.
///
/// `points` is `[n, d]` row-major (the cognition means); `k` the number of groups.
/// `table` is the precomputed list of partitions for (n, k) when it is small enough (see
/// [`Partitioner`]).
fn best_of(points: &[f32], d: usize, table: &[Vec<u8>], k: usize) -> Vec<u8> {
    let mut best = (f64::INFINITY, 0usize);
    let n = points.len() / d;
    let mut sums = vec![0f64; k * d];
    let mut counts = vec![0usize; k];
    let sq: f64 = points.iter().map(|&x| (x as f64) * (x as f64)).sum();
    for (pi, labels) in table.iter().enumerate() {
        sums.iter_mut().for_each(|s| *s = 0.0);
        counts.iter_mut().for_each(|c| *c = 0);
        for i in 0..n {
            let g = labels[i] as usize;
            counts[g] += 1;
            for c in 0..d {
                sums[g * d + c] += points[i * d + c] as f64;
            }
        }
        // Within-group SSE = Σ‖x‖² − Σ_g ‖Σ_{i∈g} x_i‖² / |g|.
        let mut between = 0.0;
        for g in 0..k {
            if counts[g] > 0 {
                let s2: f64 = sums[g * d..(g + 1) * d].iter().map(|x| x * x).sum();
                between += s2 / counts[g] as f64;
            }
        }
        let sse = sq - between;
        if sse < best.0 - 1e-12 {
            best = (sse, pi);
        }
    }
    table[best.1].clone()
}

/// Balanced k-means for large teams: farthest-point seeds, then rounds of capacity-limited
/// assignment (closest pairs first) and centroid updates.
fn balanced_kmeans(points: &[f32], d: usize, k: usize) -> Vec<u8> {
    let n = points.len() / d;
    let dist = |i: usize, c: &[f64]| -> f64 {
        (0..d)
            .map(|x| (points[i * d + x] as f64 - c[x]).powi(2))
            .sum()
    };
    let mut centres: Vec<Vec<f64>> = vec![(0..d).map(|x| points[x] as f64).collect()];
    while centres.len() < k {
        let far = (0..n)
            .max_by(|&a, &b| {
                let da = centres
                    .iter()
                    .map(|c| dist(a, c))
                    .fold(f64::INFINITY, f64::min);
                let db = centres
                    .iter()
                    .map(|c| dist(b, c))
                    .fold(f64::INFINITY, f64::min);
                da.total_cmp(&db)
            })
            .unwrap_or(0);
        centres.push((0..d).map(|x| points[far * d + x] as f64).collect());
    }
    let (small, n_big) = (n / k, n % k);
    let mut labels = vec![0u8; n];
    for _ in 0..10 {
        let mut pairs: Vec<(f64, usize, usize)> = (0..n)
            .flat_map(|i| (0..k).map(move |g| (i, g)))
            .map(|(i, g)| (dist(i, &centres[g]), i, g))
            .collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut sizes = vec![0usize; k];
        let mut big = 0usize;
        let mut done = vec![false; n];
        for &(_, i, g) in &pairs {
            if done[i] {
                continue;
            }
            // Up to `small` members freely; `n_big` groups may take one more.
            let room = sizes[g] < small || (sizes[g] == small && big < n_big);
            if !room {
                continue;
            }
            if sizes[g] == small {
                big += 1;
            }
            sizes[g] += 1;
            labels[i] = g as u8;
            done[i] = true;
        }
        let mut new = vec![vec![0f64; d]; k];
        for i in 0..n {
            for x in 0..d {
                new[labels[i] as usize][x] += points[i * d + x] as f64;
            }
        }
        for (centre, &size) in new.iter_mut().zip(&sizes) {
            centre.iter_mut().for_each(|c| *c /= size.max(1) as f64);
        }
        centres = new;
    }
    labels
}

/// Chooses groups for many time steps, with the partition tables of each group count cached.
#[derive(Debug, Clone)]
pub struct Partitioner {
    n: usize,
    tables: Vec<Option<Vec<Vec<u8>>>>,
}

impl Partitioner {
    /// For `n` items and up to `k_max` groups.
    pub fn new(n: usize, k_max: usize) -> Self {
        let tables = (0..=k_max)
            .map(|k| {
                (k >= 1 && count_balanced(n, k) <= EXACT_LIMIT).then(|| balanced_partitions(n, k))
            })
            .collect();
        Self { n, tables }
    }

    /// The group labels of the `n` points `[n, d]` split into `k` balanced groups.
    pub fn groups(&self, points: &[f32], d: usize, k: usize) -> Vec<u8> {
        let k = k.clamp(1, self.n.max(1));
        match self.tables.get(k).and_then(|t| t.as_ref()) {
            Some(table) => best_of(points, d, table, k),
            None => balanced_kmeans(points, d, k),
        }
    }
}

/// Nearest-target groups (the "with neighbourhoods" ablation, A30): each UAV joins the group
/// of its nearest active target; sizes are not balanced.
pub fn nearest_groups(uav_pos: &[[f32; 2]], target_pos: &[[f32; 2]], active: &[bool]) -> Vec<u8> {
    uav_pos
        .iter()
        .map(|p| {
            (0..target_pos.len())
                .filter(|&j| active[j])
                .min_by(|&a, &b| {
                    let da = (p[0] - target_pos[a][0]).powi(2) + (p[1] - target_pos[a][1]).powi(2);
                    let db = (p[0] - target_pos[b][0]).powi(2) + (p[1] - target_pos[b][1]).powi(2);
                    da.total_cmp(&db)
                })
                .unwrap_or(0) as u8
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn balanced_partition_counts_match_the_spec() {
        for (n, k, want) in [
            (6, 2, 10),
            (9, 3, 280),
            (9, 2, 126),
            (6, 3, 15),
            (6, 1, 1),
            (5, 2, 10),
        ] {
            let all = balanced_partitions(n, k);
            assert_eq!(all.len(), want, "({n}, {k})");
            assert_eq!(count_balanced(n, k), want, "count ({n}, {k})");
            let mut seen = std::collections::HashSet::new();
            for p in &all {
                let mut sizes = vec![0; k];
                for &g in p {
                    sizes[g as usize] += 1;
                }
                assert!(sizes.iter().all(|&s| s == n / k || s == n / k + 1), "{p:?}");
                assert!(seen.insert(p.clone()), "duplicate {p:?}");
            }
        }
    }

    #[test]
    fn exact_search_separates_two_clusters() {
        // Items 0, 2, 4 near (0, 0); 1, 3, 5 near (5, 5).
        let pts = [0.0, 0.1, 5.0, 5.1, 0.2, 0.0, 5.2, 4.9, 0.1, 0.2, 4.8, 5.0];
        let p = Partitioner::new(6, 2);
        let g = p.groups(&pts, 2, 2);
        assert_eq!(g[0], g[2]);
        assert_eq!(g[0], g[4]);
        assert_eq!(g[1], g[3]);
        assert_eq!(g[1], g[5]);
        assert_ne!(g[0], g[1]);
    }

    #[test]
    fn kmeans_for_large_teams_is_balanced_and_finds_clusters() {
        // 96 items in 4 clusters of 24 (the exact count would be astronomically large).
        let n = 96;
        assert!(count_balanced(n, 4) > EXACT_LIMIT);
        let mut pts = vec![];
        for i in 0..n {
            let c = (i % 4) as f32 * 10.0;
            pts.extend([c + (i as f32 * 0.01), -c]);
        }
        let g = Partitioner::new(n, 4).groups(&pts, 2, 4);
        let mut sizes = [0; 4];
        for &x in &g {
            sizes[x as usize] += 1;
        }
        assert_eq!(sizes, [24; 4]);
        for i in 0..n {
            assert_eq!(g[i], g[i % 4], "item {i} is with its cluster");
        }
    }

    #[test]
    fn nearest_groups_may_be_unbalanced() {
        let u = [[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [3.0, 0.0]];
        let t = [[0.0, 0.1], [3.0, 0.1]];
        assert_eq!(nearest_groups(&u, &t, &[true, true]), vec![0, 0, 0, 1]);
        assert_eq!(nearest_groups(&u, &t, &[false, true]), vec![1, 1, 1, 1]);
    }
}
