//! The one-to-one assignment of least total cost (Kuhn-Munkres, the shortest augmenting path
//! form with row and column potentials, O(n² m)).

/// Cost of a pair that may not be assigned: larger than any sum of real costs in [0, 1].
const FORBIDDEN: f64 = 1e9;

/// Assigns rows to columns one to one, minimising the total cost; `cost[r][c]` is `None` where
/// row `r` may not take column `c`. Returns, per row, its column or `None`. Every row gets a
/// column when the forbidden pairs allow it; an assignment is never worse than any other of as
/// many pairs. Costs must be finite; rows must all have the same length.
pub fn assign(cost: &[Vec<Option<f64>>]) -> Vec<Option<usize>> {
    let rows = cost.len();
    let cols = cost.first().map_or(0, |r| r.len());
    if rows == 0 || cols == 0 {
        return vec![None; rows];
    }
    let value = |r: usize, c: usize| cost[r][c].unwrap_or(FORBIDDEN);
    let pairs = if rows <= cols {
        solve(rows, cols, value)
    } else {
        let by_col = solve(cols, rows, |c, r| value(r, c));
        let mut out = vec![None; rows];
        for (c, r) in by_col.into_iter().enumerate() {
            if let Some(r) = r {
                out[r] = Some(c);
            }
        }
        out
    };
    pairs.into_iter().enumerate().map(|(r, c)| c.filter(|&c| cost[r][c].is_some())).collect()
}

/// `n <= m`: assigns each of `n` rows a distinct column of `m`.
fn solve(n: usize, m: usize, a: impl Fn(usize, usize) -> f64) -> Vec<Option<usize>> {
    // 1-based arrays, column 0 the virtual start (the classic formulation).
    let (mut u, mut v) = (vec![0.0; n + 1], vec![0.0; m + 1]);
    let (mut p, mut way) = (vec![0usize; m + 1], vec![0usize; m + 1]);
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let (mut delta, mut j1) = (f64::INFINITY, 0);
            for j in 1..=m {
                if !used[j] {
                    let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=m {
        if p[j] != 0 {
            out[p[j] - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The least total cost over every one-to-one assignment, by brute force.
    fn brute(cost: &[Vec<Option<f64>>]) -> (usize, f64) {
        fn go(r: usize, cost: &[Vec<Option<f64>>], used: &mut Vec<bool>, acc: (usize, f64), best: &mut (usize, f64)) {
            if r == cost.len() {
                if acc.0 > best.0 || (acc.0 == best.0 && acc.1 < best.1 - 1e-12) {
                    *best = acc;
                }
                return;
            }
            go(r + 1, cost, used, acc, best);
            for c in 0..cost[r].len() {
                if let (false, Some(x)) = (used[c], cost[r][c]) {
                    used[c] = true;
                    go(r + 1, cost, used, (acc.0 + 1, acc.1 + x), best);
                    used[c] = false;
                }
            }
        }
        let mut best = (0, 0.0);
        go(0, cost, &mut vec![false; cost[0].len()], (0, 0.0), &mut best);
        best
    }

    fn total(cost: &[Vec<Option<f64>>], a: &[Option<usize>]) -> (usize, f64) {
        let pairs: Vec<_> = a.iter().enumerate().filter_map(|(r, c)| c.map(|c| (r, c))).collect();
        let mut cols: Vec<_> = pairs.iter().map(|p| p.1).collect();
        cols.sort();
        cols.dedup();
        assert_eq!(cols.len(), pairs.len(), "a column taken twice: {a:?}");
        (pairs.len(), pairs.iter().map(|&(r, c)| cost[r][c].unwrap()).sum())
    }

    #[test]
    fn a_greedy_choice_is_not_taken_when_the_total_is_worse() {
        // Greedy takes (0,0) = 0.1 and leaves row 1 with 0.9; the optimum is 0.2 + 0.3.
        let cost = vec![vec![Some(0.1), Some(0.2)], vec![Some(0.3), Some(0.9)]];
        assert_eq!(assign(&cost), vec![Some(1), Some(0)]);
    }

    #[test]
    fn matches_brute_force_on_random_rectangular_matrices_with_forbidden_pairs() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for trial in 0..300 {
            let (rows, cols) = (1 + trial % 5, 1 + (trial / 5) % 5);
            let cost: Vec<Vec<Option<f64>>> = (0..rows)
                .map(|_| {
                    (0..cols)
                        .map(|_| if next() < 0.3 { None } else { Some((next() * 100.0).round() / 100.0) })
                        .collect()
                })
                .collect();
            let got = total(&cost, &assign(&cost));
            let want = brute(&cost);
            assert_eq!(got.0, want.0, "pairs, trial {trial}: {cost:?}");
            assert!((got.1 - want.1).abs() < 1e-9, "cost {} vs {}, trial {trial}: {cost:?}", got.1, want.1);
        }
    }

    #[test]
    fn forbidden_pairs_are_never_assigned() {
        let cost = vec![vec![None, None], vec![Some(0.5), None]];
        assert_eq!(assign(&cost), vec![None, Some(0)]);
        assert_eq!(assign(&[]), Vec::<Option<usize>>::new());
    }
}
