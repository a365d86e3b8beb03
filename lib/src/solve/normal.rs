//! The sparse normal equations `J^T W J dx = -J^T W r` of a problem, assembled into a fixed
//! pattern and factored by faer's sparse Cholesky.
//!
//! The pattern (3x3 blocks between particles that share a row, the lower triangle, laid out in
//! the blocks' fill-reducing order so that the factorisation reads the values where they are
//! assembled) depends only on the problem's rows, so it and the symbolic factorisation are
//! computed once and reused for every iteration and every frame of a stream.

use super::eval::Problem;
use super::factor::{Cholesky, block_order};

/// Assembled normal equations with a cached symbolic factorisation.
#[derive(Default)]
pub(crate) struct NormalEquations {
    /// Fingerprint of the pattern the cache was built for.
    key: Option<(usize, usize, usize)>,
    n: usize,
    /// Column pointers of the pattern: the lower triangle, the unknowns' blocks in the
    /// factorisation's order (the same as the factorisation's own).
    col_ptr: Vec<usize>,
    /// Each unknown block's place in that order.
    place: Vec<usize>,
    /// For each row of the problem, for each pair (j <= k) of its particles' positions within
    /// the row, the value slot base of their block (or [`FIXED`] when either is fixed). 32
    /// bits: a pattern with more entries is refused by the factorisation (`factor.rs`).
    pair_slot: Vec<u32>,
    pair_offset: Vec<usize>,
    /// Whether row k + 1 has row k's particles (a bend goal's in-plane and lateral rows):
    /// the two are assembled in one pass over their pairs.
    twin: Vec<bool>,
    /// Slot of each unknown block's diagonal entries (a, a).
    diag_slot: Vec<[usize; 3]>,
    /// The pattern's Cholesky factorisation (symbolic part once, numeric per solve).
    cholesky: Option<Cholesky>,
    /// Whether compressed rows' geometric stiffness is left out.
    tension_only: bool,
    /// Values of `J^T W J` in the pattern's layout.
    pub values: Vec<f64>,
    /// `J^T W r`, three entries per unknown.
    pub gradient: Vec<f64>,
    /// Diagonal of the Gauss-Newton part `J^T W J` (the damping scale), three per unknown.
    gn_diagonal: Vec<f64>,
    /// The assembled diagonal entries while a factorisation adds its damping to them.
    held_diagonal: Vec<f64>,
}

/// `pair_slot` of a pair with a fixed particle.
const FIXED: u32 = u32::MAX;

/// Where a block sits in the lower-triangular layout: block column `c` (the smaller place of
/// the two), block row at position `q` of that column's sorted list of block rows (the
/// diagonal block first, at 0). Its entry (row x, column y) of the block is value slot
/// `col_ptr[3c + y] + 3q + x - y` (the diagonal block holds x >= y only).
#[derive(Clone, Copy)]
struct BlockPos {
    /// Position of the block row within its block column's sorted list.
    q: usize,
    /// The block column.
    c: usize,
}

impl BlockPos {
    fn slot(self, x: usize, y: usize, col_ptr: &[usize]) -> usize {
        col_ptr[3 * self.c + y] + 3 * self.q + x - y
    }
}

impl NormalEquations {
    fn build(&mut self, p: &Problem) {
        // A pattern built before is let go first, not held beside the new one.
        self.cholesky = None;
        self.pair_slot = Vec::new();
        self.values = Vec::new();
        let nb = p.unknowns;
        // Block adjacency: for each block column J, the block rows I <= J, collected through
        // the rows that touch J with a marker against repeats (pushing every pair of every row
        // and deduplicating after held 150 MB at 10 224 modules for a 6 MB result).
        let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); nb];
        for k in 0..p.rows() {
            for &q in p.particles_of(k) {
                if let Some(b) = p.unknown[q] {
                    rows_of[b].push(k);
                }
            }
        }
        let mut seen = vec![usize::MAX; nb];
        let mut bp = Vec::with_capacity(nb + 1);
        let mut bi = Vec::new();
        bp.push(0);
        let mut column = Vec::new();
        for (j, rows) in rows_of.iter().enumerate() {
            column.clear();
            column.push(j);
            seen[j] = j;
            for &k in rows {
                for &q in p.particles_of(k) {
                    if let Some(i) = p.unknown[q]
                        && i < j
                        && seen[i] != j
                    {
                        seen[i] = j;
                        column.push(i);
                    }
                }
            }
            column.sort_unstable();
            bi.extend_from_slice(&column);
            bp.push(bi.len());
        }
        drop((rows_of, seen, column));
        // The blocks' minimum-degree order; the pattern is laid out in it, so that the
        // factorisation reads the assembled values in place.
        let (order, place) = block_order(nb, &bp, &bi).unwrap_or_else(|| {
            tracing::warn!(
                unknowns = nb,
                "no fill-reducing order: the unknowns' own used"
            );
            ((0..nb).collect(), (0..nb).collect())
        });
        // Each block column (in the new places) with its block rows at or below it, sorted.
        let (lower_ptr, lower_idx) = {
            let mut ptr = vec![0usize; nb + 1];
            for j in 0..nb {
                for &i in &bi[bp[j]..bp[j + 1]] {
                    ptr[place[i].min(place[j]) + 1] += 1;
                }
            }
            for c in 0..nb {
                ptr[c + 1] += ptr[c];
            }
            let mut next = ptr.clone();
            let mut idx = vec![0usize; bi.len()];
            for j in 0..nb {
                for &i in &bi[bp[j]..bp[j + 1]] {
                    let (a, b) = (place[i], place[j]);
                    let c = a.min(b);
                    idx[next[c]] = a.max(b);
                    next[c] += 1;
                }
            }
            for c in 0..nb {
                idx[ptr[c]..ptr[c + 1]].sort_unstable();
            }
            (ptr, idx)
        };
        drop((bp, bi));
        let n = 3 * nb;
        let mut col_ptr = Vec::with_capacity(n + 1);
        // 32-bit, as the factorisation keeps them (a larger index is refused there).
        let mut row_idx: Vec<u32> = Vec::new();
        col_ptr.push(0);
        for c in 0..nb {
            for y in 0..3 {
                for &r in &lower_idx[lower_ptr[c]..lower_ptr[c + 1]] {
                    let first = if r == c { y } else { 0 };
                    row_idx
                        .extend((first..3).map(|x| u32::try_from(3 * r + x).unwrap_or(u32::MAX)));
                }
                col_ptr.push(row_idx.len());
            }
        }
        // The position of block row r in block column c's sorted list.
        let position = |r: usize, c: usize| {
            lower_idx[lower_ptr[c]..lower_ptr[c + 1]]
                .binary_search(&r)
                .unwrap_or_default()
        };
        let pos = |ia: usize, ib: usize| {
            let (a, b) = (place[ia], place[ib]);
            let (c, r) = (a.min(b), a.max(b));
            BlockPos {
                q: position(r, c),
                c,
            }
        };
        let pairs: usize = (0..p.rows())
            .map(|k| {
                let n = p.particles_of(k).len();
                n * (n + 1) / 2
            })
            .sum();
        let mut pair_slot = Vec::with_capacity(pairs);
        let mut pair_offset = vec![0];
        for k in 0..p.rows() {
            let parts = p.particles_of(k);
            for (a, &pa) in parts.iter().enumerate() {
                for &pb in &parts[a..] {
                    let s = match (p.unknown[pa], p.unknown[pb]) {
                        // Encode the block by the slot of its (0, 0) entry; the column
                        // stride is resolved at assembly from col_ptr.
                        (Some(ia), Some(ib)) => {
                            u32::try_from(pos(ia, ib).slot(0, 0, &col_ptr)).unwrap_or(FIXED)
                        }
                        _ => FIXED,
                    };
                    pair_slot.push(s);
                }
            }
            pair_offset.push(pair_slot.len());
        }
        let diag_slot = (0..nb)
            .map(|j| {
                let d = pos(j, j);
                [
                    d.slot(0, 0, &col_ptr),
                    d.slot(1, 1, &col_ptr),
                    d.slot(2, 2, &col_ptr),
                ]
            })
            .collect();
        drop((lower_ptr, lower_idx));
        let entries = row_idx.len();
        let fwd = order
            .iter()
            .flat_map(|&b| (0..3).map(move |x| 3 * b + x))
            .collect();
        drop(order);
        let narrow: Option<Vec<u32>> = col_ptr.iter().map(|&c| u32::try_from(c).ok()).collect();
        self.cholesky = narrow.and_then(|cp| Cholesky::new(cp, row_idx, fwd));
        self.n = n;
        self.values = vec![0.0; entries];
        self.col_ptr = col_ptr;
        self.place = place;
        self.twin = (0..p.rows())
            .map(|k| k + 1 < p.rows() && p.particles_of(k) == p.particles_of(k + 1))
            .collect();
        self.pair_slot = pair_slot;
        self.pair_offset = pair_offset;
        self.diag_slot = diag_slot;
        self.gradient = vec![0.0; n];
        self.key = Some((p.unknowns, p.rows(), p.row_particles.len()));
        tracing::debug!(
            unknowns = nb,
            rows = p.rows(),
            pairs = self.pair_slot.len(),
            entries = self.values.len(),
            "normal equations pattern"
        );
    }

    /// Assembles `J^T W J` plus the distance rows' geometric stiffness, and `J^T W r` less the
    /// loads, from the problem's last evaluation (with Jacobian). With `tension_only`, compressed rows'
    /// (negative) geometric stiffness is left out, which keeps the matrix positive
    /// semi-definite where the full Hessian is not.
    pub fn assemble_with(&mut self, p: &Problem, tension_only: bool) {
        self.tension_only = tension_only;
        self.assemble(p);
    }

    /// Assembles as [`NormalEquations::assemble_with`] with the full geometric stiffness (or
    /// the setting of the last `assemble_with`).
    pub fn assemble(&mut self, p: &Problem) {
        if self.key != Some((p.unknowns, p.rows(), p.row_particles.len())) {
            self.build(p);
        }
        self.values.iter_mut().for_each(|v| *v = 0.0);
        self.gradient.iter_mut().for_each(|v| *v = 0.0);
        let mut k = 0;
        while k < p.rows() {
            // A row and, when it has the same particles, the next one: two copies of the
            // pass, so that a single row does not carry its absent twin's zeros through every
            // block.
            if self.twin[k] {
                self.add_rows::<true>(p, k);
                k += 2;
            } else {
                self.add_rows::<false>(p, k);
                k += 1;
            }
        }
        p.add_load_gradient(&mut self.gradient);
        self.gn_diagonal.resize(self.n, 0.0);
        for (j, s) in self.diag_slot.iter().enumerate() {
            for c in 0..3 {
                self.gn_diagonal[3 * j + c] = self.values[s[c]];
            }
        }
        self.add_geometric(p);
    }

    /// Adds row `k`'s Gauss-Newton blocks and gradient, and with `TWIN` those of row `k + 1`
    /// over the same particles, in one pass over the particle pairs.
    fn add_rows<const TWIN: bool>(&mut self, p: &Problem, k: usize) {
        // The gradient's weights, and the matrix's (scaled by each row's curvature).
        let w = p.row_weight[k];
        let r = p.r[k];
        let o = p.row_offset[k];
        let (w2, r2, o2) = if TWIN {
            (p.row_weight[k + 1], p.r[k + 1], p.row_offset[k + 1])
        } else {
            (0.0, 0.0, o)
        };
        let wm = w * p.row_curvature[k];
        let wm2 = if TWIN {
            w2 * p.row_curvature[k + 1]
        } else {
            0.0
        };
        let parts = p.particles_of(k);
        let mut pair = self.pair_offset[k];
        for (a, &pa) in parts.iter().enumerate() {
            let ga = p.jac[o + a];
            let ha = p.jac[o2 + a];
            if let Some(ia) = p.unknown[pa] {
                for c in 0..3 {
                    self.gradient[3 * ia + c] += if TWIN {
                        w * r * ga[c] + w2 * r2 * ha[c]
                    } else {
                        w * r * ga[c]
                    };
                }
            }
            for (boff, &pb) in parts[a..].iter().enumerate() {
                let s = self.pair_slot[pair];
                pair += 1;
                if s == FIXED {
                    continue;
                }
                let s = s as usize;
                let gb = p.jac[o + a + boff];
                let hb = p.jac[o2 + a + boff];
                let (ia, ib) = (p.unknown[pa].unwrap_or(0), p.unknown[pb].unwrap_or(0));
                let (la, lb) = (self.place[ia], self.place[ib]);
                // Block (R, C) below the diagonal (R the later place) holds g_R g_C^T;
                // entry (x, y) is row 3R+x, column 3C+y.
                let (gr, gc, hr, hc, same) = if la > lb {
                    (ga, gb, ha, hb, false)
                } else if la < lb {
                    (gb, ga, hb, ha, false)
                } else {
                    (ga, gb, ha, hb, true)
                };
                let c = la.min(lb);
                let q3 = s - self.col_ptr[3 * c]; // 3 * q
                for y in 0..3 {
                    let col_start = self.col_ptr[3 * c + y] + q3 - y;
                    let first = if same { y } else { 0 };
                    let (wy, w2y) = (wm * gc[y], wm2 * hc[y]);
                    // Distinct particles have distinct unknowns, so `same` means a
                    // particle paired with itself: its diagonal block gets g g^T.
                    for x in first..3 {
                        self.values[col_start + x] += if TWIN {
                            gr[x] * wy + hr[x] * w2y
                        } else {
                            gr[x] * wy
                        };
                    }
                }
            }
        }
    }

    /// `J^T W r` less the loads at the problem's last evaluation (with Jacobian), without the
    /// matrix, into a reused buffer.
    pub fn gradient_into(&self, p: &Problem, g: &mut Vec<f64>) {
        g.clear();
        g.resize(3 * p.unknowns, 0.0);
        for k in 0..p.rows() {
            let (w, r, o) = (p.row_weight[k], p.r[k], p.row_offset[k]);
            for (a, &pa) in p.particles_of(k).iter().enumerate() {
                if let Some(u) = p.unknown[pa] {
                    for c in 0..3 {
                        g[3 * u + c] += w * r * p.jac[o + a][c];
                    }
                }
            }
        }
        p.add_load_gradient(g);
    }

    /// Diagonal entries of the Gauss-Newton part `J^T W J`, three per unknown.
    pub fn diagonal(&self) -> &[f64] {
        &self.gn_diagonal
    }

    /// Adds the distance rows' geometric stiffness `c (I - u u^T)` to the assembled matrix.
    fn add_geometric(&mut self, p: &Problem) {
        for &(row, c, u) in &p.geometric {
            if self.tension_only && c < 0.0 {
                continue;
            }
            let parts = p.particles_of(row);
            let (ua, ub) = (p.unknown[parts[0]], p.unknown[parts[1]]);
            let block = |x: usize, y: usize| {
                let id = if x == y { 1.0 } else { 0.0 };
                c * (id - u[x] * u[y])
            };
            for j in [ua, ub].into_iter().flatten() {
                let c = self.place[j];
                for y in 0..3 {
                    let col = self.col_ptr[3 * c + y] - y;
                    for x in y..3 {
                        self.values[col + x] += block(x, y);
                    }
                }
            }
            if let (Some(ia), Some(ib)) = (ua, ub) {
                // The row's pairs are (0, 0), (0, 1), (1, 1): the second is the off-diagonal
                // block's (0, 0) slot (the block is symmetric: either orientation).
                let c = self.place[ia].min(self.place[ib]);
                let q3 = self.pair_slot[self.pair_offset[row] + 1] as usize - self.col_ptr[3 * c];
                for y in 0..3 {
                    let col = self.col_ptr[3 * c + y] + q3 - y;
                    for x in 0..3 {
                        self.values[col + x] -= block(x, y);
                    }
                }
            }
        }
    }

    /// Solves `(H + lambda diag(H) + eps I) dx = -g`; `None` when the factorisation fails.
    pub fn solve_step(&mut self, lambda: f64) -> Option<Vec<f64>> {
        if !self.factor(lambda) {
            return None;
        }
        let gradient = std::mem::take(&mut self.gradient);
        let step = self.resolve(&gradient);
        self.gradient = gradient;
        step
    }

    /// Inverse iteration for the smallest eigenvalue of the assembled matrix (plus the same
    /// `eps I` as [`NormalEquations::solve_step`]) reduced to the entries `dofs` (its Schur
    /// complement there: the other entries follow at their optimum), whose inverse is the
    /// `dofs` block of the matrix's inverse. Returns the eigenvalue, the full vector
    /// `H^-1 [lambda x; 0]` (its `dofs` part the unit eigenvector `x`, the rest the optimal
    /// follow-up), the iterations run and whether the iteration met `tolerance` (relative
    /// change of the eigenvalue between two steps; where two eigenvalues nearly coincide the
    /// vector is then some soft motion of their plane). `None` when the matrix does not factor
    /// or the iteration breaks down.
    pub fn softest_reduced_mode(
        &mut self,
        dofs: &[usize],
        max_iterations: usize,
        tolerance: f64,
    ) -> Option<(f64, Vec<f64>, usize, bool)> {
        if dofs.is_empty() || dofs.iter().any(|&d| d >= self.n) {
            return None;
        }
        if !self.factor(0.0) {
            return None;
        }
        let cholesky = self.cholesky.as_mut()?;
        // A fixed start with a part along every direction (no mode is orthogonal to it but by
        // accident), normalised.
        let mut x = super::fixed_sequence(dofs.len(), 1);
        let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        x.iter_mut().for_each(|v| *v /= norm);
        let mut full = vec![0.0; self.n];
        let mut mu = 0.0;
        let mut last_mu = 0.0;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < max_iterations {
            iterations += 1;
            full.iter_mut().for_each(|v| *v = 0.0);
            for (&d, &v) in dofs.iter().zip(&x) {
                full[d] = v;
            }
            if !cholesky.solve(&mut full) {
                return None;
            }
            let y: Vec<f64> = dofs.iter().map(|&d| full[d]).collect();
            // Rayleigh quotient of the reduced inverse: 1 / lambda.
            mu = x.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>();
            let ny = y.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(mu.is_finite() && mu > 0.0 && ny.is_finite() && ny > 0.0) {
                return None;
            }
            x.iter_mut().zip(&y).for_each(|(a, b)| *a = b / ny);
            // The Rayleigh quotient rises monotonically to 1 / lambda_min, its error shrinking
            // as (lambda_1 / lambda_2)^(2k): twice as fast as the vector's, which near a
            // degenerate pair (a symmetric net's) does not settle at all.
            if (mu - last_mu).abs() < tolerance * mu {
                converged = true;
                break;
            }
            last_mu = mu;
        }
        // The full vector of the last solve belongs to the previous x; scaled by 1 / mu its
        // dofs part is (to the iteration's accuracy) the eigenvector.
        full.iter_mut().for_each(|v| *v /= mu);
        Some((1.0 / mu, full, iterations, converged))
    }

    /// Factors the assembled matrix plus `lambda diag(H) + eps I` (see [`diagonal_shift`]);
    /// false when there is no pattern or it is not positive definite. The damping is added
    /// to the diagonal entries in place for the factorisation and then taken off again by
    /// restoring the held entries, so that the assembled values stay exact for the next
    /// damping (a rejected step refactors the same matrix).
    fn factor(&mut self, lambda: f64) -> bool {
        let Some(cholesky) = self.cholesky.as_mut() else {
            return false;
        };
        self.held_diagonal.clear();
        self.held_diagonal
            .extend(self.diag_slot.iter().flatten().map(|&s| self.values[s]));
        for (s, add) in diagonal_shift(&self.diag_slot, &self.gn_diagonal, lambda) {
            self.values[s] += add;
        }
        let factored = cholesky.factor(&self.values);
        for (&s, &v) in self.diag_slot.iter().flatten().zip(&self.held_diagonal) {
            self.values[s] = v;
        }
        factored
    }

    /// Solves the last factored system for another gradient: `-(H + damping)^-1 g`.
    pub fn resolve(&mut self, gradient: &[f64]) -> Option<Vec<f64>> {
        let cholesky = self.cholesky.as_mut()?;
        let mut rhs: Vec<f64> = gradient.iter().map(|g| -g).collect();
        cholesky.solve(&mut rhs).then_some(rhs)
    }
}

/// The diagonal damping of a factorisation: `lambda diag(H) + eps` on each unknown's three
/// diagonal entries (`diag` the Gauss-Newton diagonal), `eps` a 1e-12 of the largest of them,
/// so that an exact zero-energy direction still factors.
fn diagonal_shift<'a>(
    diag_slot: &'a [[usize; 3]],
    diag: &'a [f64],
    lambda: f64,
) -> impl Iterator<Item = (usize, f64)> + 'a {
    let max_diag = diag.iter().fold(0.0f64, |m, &d| m.max(d));
    let eps = (max_diag * 1e-12).max(1e-300);
    diag_slot.iter().enumerate().flat_map(move |(j, s)| {
        s.iter()
            .enumerate()
            .map(move |(c, &i)| (i, lambda * diag[3 * j + c] + eps))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::eval::Goal;
    use crate::solve::{Limits, Solver};

    /// A spring (a distance row, weight `k`, rest `rest`) from a fixed particle to a free one;
    /// both carry a constant load `f` along -z.
    fn hanging_spring(k: f64, rest: f64, f: f64) -> Problem {
        let mut p = Problem::default();
        p.add_particle([0.0, 0.0, 0.0], true);
        p.add_particle([0.01, 0.0, -rest], false);
        let t = p.term("length");
        let row = p.add_row(t, k, &[0, 1]);
        p.goals.push(Goal::Distance { row, rest });
        p.loads = vec![(1, [0.0, 0.0, -f]), (0, [0.0, 0.0, -f])];
        p.max_step = 0.05;
        p
    }

    /// The loads enter the energy as `-f . x` and its gradient as `-f`: the assembled and the
    /// matrix-free gradients both match central differences of the energy (the fixed
    /// particle's load, a constant, is left out of both).
    #[test]
    fn a_load_is_a_linear_potential_in_the_energy_and_its_gradient() {
        let mut p = hanging_spring(50.0, 0.3, 2.0);
        p.evaluate(true);
        let mut g = Vec::new();
        let ne = NormalEquations::default();
        ne.gradient_into(&p, &mut g);
        let mut assembled = NormalEquations::default();
        assembled.assemble(&p);
        for c in 0..3 {
            let h = 1e-6;
            let at = |d: f64| {
                let mut q = p.clone();
                q.x[1][c] += d;
                q.evaluate(false);
                q.energy()
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                (fd - g[c]).abs() < 1e-6,
                "coord {c}: fd {fd}, gradient {}",
                g[c]
            );
            assert!((assembled.gradient[c] - g[c]).abs() < 1e-12);
        }
        let without = {
            let mut q = p.clone();
            q.loads.clear();
            q.evaluate(false);
            q.energy()
        };
        assert!((without - p.energy() - (-2.0 * p.x[1][2])).abs() < 1e-12);
    }

    /// A particle slung between two fixed ones by two springs (weight `k`, rest `rest`, the
    /// fixed ends `rest` either side of it), loaded by `f` along -z.
    fn sling(k: f64, rest: f64, f: f64) -> Problem {
        let mut p = Problem::default();
        p.add_particle([-rest, 0.0, 0.0], true);
        p.add_particle([rest, 0.0, 0.0], true);
        p.add_particle([0.02, 0.0, -0.05], false);
        let t = p.term("length");
        for end in [0, 1] {
            let row = p.add_row(t, k, &[end, 2]);
            p.goals.push(Goal::Distance { row, rest });
        }
        p.loads = vec![(2, [0.0, 0.0, -f])];
        p.max_step = 0.05;
        p
    }

    /// Both solvers hang the load where the springs' pull balances it: at the sag `z` with
    /// `2 k (s - rest) z / s = f`, `s = sqrt(rest^2 + z^2)` (found here by bisection).
    #[test]
    fn both_solvers_hang_a_load_where_the_springs_balance_it() {
        let (k, rest, f) = (200.0, 0.3, 5.0);
        let pull = |z: f64| {
            let s = (rest * rest + z * z).sqrt();
            2.0 * k * (s - rest) * z / s - f
        };
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if pull(mid) > 0.0 { hi = mid } else { lo = mid }
        }
        let sag = 0.5 * (lo + hi);
        for solver in [Solver::Fast, Solver::Dr] {
            let mut p = sling(k, rest, f);
            let mut ne = NormalEquations::default();
            let out = solver.run(
                &mut p,
                &mut ne,
                Limits {
                    tolerance: 1e-6,
                    max_iterations: if solver == Solver::Fast { 100 } else { 200_000 },
                },
            );
            assert!(out.converged, "{solver:?}: {out:?}");
            let x = p.x[2];
            assert!(x[0].abs() < 1e-5 && x[1].abs() < 1e-9, "{solver:?}: {x:?}");
            assert!(
                (x[2] + sag).abs() < 1e-6,
                "{solver:?}: z {} not {}",
                x[2],
                -sag
            );
        }
    }
}
