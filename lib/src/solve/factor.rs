//! The sparse Cholesky factorisation of a fixed symmetric pattern laid out in its own
//! fill-reducing order, so that a factorisation reads the assembled values where they are.
//!
//! faer's high-level `Llt` permutes the matrix (`permute_self_adjoint_to_unsorted`) and
//! allocates the factor and its workspace at every numeric factorisation: on the wall's
//! refinement that was 8 % of an iteration, as much as the supernodal factorisation's own
//! kernels there. Here the caller orders the unknowns once ([`block_order`]: faer's
//! approximate minimum degree), lays its pattern out in that order in the lower triangle (the
//! triangle faer's supernodal factorisation reads), and assembles into it: no permuted copy of
//! the values, no slot map from one layout to the other (12 of the 28 bytes an entry held
//! before, 50 MB at 10 224 modules). The factor and its workspace live as long as the pattern.
//!
//! The normal equations come in dense 3 x 3 blocks (one per particle pair). Their
//! minimum-degree order is found on the block pattern and kept block-wise (a ninth of the
//! scalar analysis's work; the scalar analysis's own supervariables are these blocks), and
//! the supernodal factorisation is always chosen: faer's flop-ratio rule picked the
//! simplicial one for the wall's refinement in that order, 40 % slower per iteration.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{simplicial, supernodal};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef, utils};
use faer::{Conj, MatMut, Par};

/// A symmetric pattern's supernodal Cholesky factorisation, symbolic part computed once.
pub(crate) struct Cholesky {
    n: usize,
    /// faer's supernodal symbolic factorisation of the pattern as laid out (no permutation of
    /// its own).
    symbolic: supernodal::SymbolicSupernodalCholesky<u32>,
    /// `fwd[i]`: the caller's index of the pattern's index i (the order the pattern is laid
    /// out in); right-hand sides come and go in the caller's indices.
    fwd: Vec<usize>,
    /// The pattern: the lower triangle, rows sorted in each column. 32-bit indices, as in
    /// faer's symbolic factorisation (half the bytes of its supernodes' row lists): a pattern
    /// of 4 billion entries would not fit in memory with its factor in any case.
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    /// The factor's values and the workspace, reused.
    factor: Vec<f64>,
    scratch: MemBuffer,
    /// The permuted right-hand side.
    rhs: Vec<f64>,
    /// Whether `factor` holds a successful factorisation of the last values.
    factored: bool,
}

/// The approximate-minimum-degree order of a block pattern (`nb` blocks, one triangle of its
/// adjacency in compressed columns `(col_ptr, row_idx)`, rows sorted, the diagonal
/// included): `(fwd, inv)` with `fwd[k]` the block placed k-th and `inv[b]` the place of
/// block b. `None` when faer cannot order it. The order is a valid one for any pattern; its
/// quality (the factor's fill) is the scalar order's when the blocks are dense.
pub(crate) fn block_order(
    nb: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
) -> Option<(Vec<usize>, Vec<usize>)> {
    if col_ptr.len() != nb + 1 || col_ptr.last() != Some(&row_idx.len()) {
        return None;
    }
    let blocks = SymbolicSparseColMatRef::new_checked(nb, nb, col_ptr, None, row_idx);
    let (mut fwd, mut inv) = (vec![0usize; nb], vec![0usize; nb]);
    let mut scratch = MemBuffer::try_new(amd::order_scratch::<usize>(nb, row_idx.len())).ok()?;
    amd::order(
        &mut fwd,
        &mut inv,
        blocks,
        amd::Control::default(),
        MemStack::new(&mut scratch),
    )
    .ok()?;
    Some((fwd, inv))
}

/// The upper triangle of a pattern given by its lower one (`n` columns, checked): the same
/// entries, by columns of the transpose, rows sorted. faer's own transpose, on values of no
/// size (only the pattern is wanted); `None` when its workspace cannot be had.
fn transpose(n: usize, col_ptr: &[u32], row_idx: &[u32]) -> Option<(Vec<u32>, Vec<u32>)> {
    // SAFETY: the caller checked the pattern (sorted, in-bounds rows, monotone pointers).
    let lower = unsafe { SymbolicSparseColMatRef::new_unchecked(n, n, col_ptr, None, row_idx) };
    let (none, mut transposed) = (vec![(); row_idx.len()], vec![(); row_idx.len()]);
    let (mut up_ptr, mut up_idx) = (vec![0u32; n + 1], vec![0u32; row_idx.len()]);
    let mut scratch = MemBuffer::try_new(utils::transpose_scratch::<u32>(n, n)).ok()?;
    utils::transpose(
        &mut transposed,
        &mut up_ptr,
        &mut up_idx,
        SparseColMatRef::new(lower, &none),
        MemStack::new(&mut scratch),
    );
    Some((up_ptr, up_idx))
}

/// The floating-point operations of one numeric factorisation of a supernodal pattern, a
/// multiply-add counted as two: a supernode of `k` columns with `m` rows below them costs
/// `k^3 / 3` for its dense diagonal block, `m k^2` for the rows below it and `m^2 k` for its
/// update of the later columns (the textbook dense counts; faer's kernels do these three).
/// What a factorisation cannot cost less than on a machine of a given speed, whatever its
/// implementation (`docs/bench.md`, "What a factorisation costs").
pub(crate) fn factor_flops(symbolic: &supernodal::SymbolicSupernodalCholesky<u32>) -> f64 {
    (0..symbolic.n_supernodes())
        .map(|s| {
            let k = (symbolic.supernode_end()[s] - symbolic.supernode_begin()[s]) as f64;
            let m = symbolic.supernode(s).pattern().len() as f64;
            k * k * k / 3.0 + m * k * k + m * m * k
        })
        .sum()
}

impl Cholesky {
    /// The symbolic factorisation of an `n x n` symmetric pattern given as its lower triangle
    /// `(col_ptr, row_idx)` (rows sorted in each column, every diagonal entry present), laid
    /// out in the order the factorisation eliminates: `fwd[i]` is the caller's index of
    /// pattern index i. `None` when the pattern is malformed, has `u32::MAX` entries or more,
    /// or faer cannot analyse it.
    pub fn new(col_ptr: Vec<u32>, row_idx: Vec<u32>, fwd: Vec<usize>) -> Option<Self> {
        let n = fwd.len();
        if n >= u32::MAX as usize || row_idx.len() >= u32::MAX as usize {
            return None;
        }
        let pointers = col_ptr.len() == n + 1
            && col_ptr.first() == Some(&0)
            && col_ptr.last().map(|&c| c as usize) == Some(row_idx.len())
            && col_ptr.windows(2).all(|w| w[0] <= w[1]);
        if !pointers {
            return None;
        }
        // Checked once here: sorted, in bounds, monotone (a factorisation then trusts it).
        let lower_sorted = (0..n).all(|j| {
            let rows = &row_idx[col_ptr[j] as usize..col_ptr[j + 1] as usize];
            rows.first() == Some(&(j as u32))
                && rows.last().is_some_and(|&r| (r as usize) < n)
                && rows.windows(2).all(|w| w[0] < w[1])
        });
        let mut seen = vec![false; n];
        let permutation = fwd
            .iter()
            .all(|&o| o < n && !std::mem::replace(&mut seen[o], true));
        if !lower_sorted || !permutation {
            return None;
        }
        drop(seen);
        // faer's analysis reads the upper triangle: the lower one transposed, for the
        // analysis only.
        let (up_ptr, up_idx) = transpose(n, &col_ptr, &row_idx)?;
        let upper = SymbolicSparseColMatRef::new_checked(n, n, &up_ptr, None, &up_idx);
        let mut etree = vec![0i32; n];
        let mut col_counts = vec![0u32; n];
        let req = simplicial::prefactorize_symbolic_cholesky_scratch::<u32>(n, up_idx.len())
            .or(supernodal::factorize_supernodal_symbolic_cholesky_scratch::<u32>(n));
        let mut analysis = MemBuffer::try_new(req).ok()?;
        let tree = simplicial::prefactorize_symbolic_cholesky(
            &mut etree,
            &mut col_counts,
            upper,
            MemStack::new(&mut analysis),
        );
        let symbolic = supernodal::factorize_supernodal_symbolic_cholesky(
            upper,
            tree,
            &col_counts,
            MemStack::new(&mut analysis),
            Default::default(),
        )
        .ok()?;
        drop((etree, col_counts, analysis, up_ptr, up_idx));
        let req = supernodal::factorize_supernodal_numeric_llt_scratch::<u32, f64>(
            &symbolic,
            Par::Seq,
            Default::default(),
        )
        .or(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let scratch = MemBuffer::try_new(req).ok()?;
        tracing::debug!(
            n,
            entries = row_idx.len(),
            factor_values = symbolic.len_val(),
            supernodes = symbolic.n_supernodes(),
            flops = factor_flops(&symbolic),
            "cholesky pattern"
        );
        Some(Self {
            n,
            factor: vec![0.0; symbolic.len_val()],
            symbolic,
            fwd,
            col_ptr,
            row_idx,
            scratch,
            rhs: vec![0.0; n],
            factored: false,
        })
    }

    /// Factors the matrix with these values of the pattern's entries; false when it is not
    /// positive definite or the values do not fit the pattern.
    pub fn factor(&mut self, values: &[f64]) -> bool {
        self.factored = false;
        if values.len() != self.row_idx.len() {
            return false;
        }
        // SAFETY: the pattern was checked in `new` (sorted, in-bounds rows, monotone column
        // pointers) and has not changed since.
        let pattern = unsafe {
            SymbolicSparseColMatRef::new_unchecked(
                self.n,
                self.n,
                &self.col_ptr,
                None,
                &self.row_idx,
            )
        };
        let mat = SparseColMatRef::new(pattern, values);
        let stack = MemStack::new(&mut self.scratch);
        let started = std::time::Instant::now();
        self.factored = supernodal::factorize_supernodal_numeric_llt(
            &mut self.factor,
            mat,
            LltRegularization::default(),
            &self.symbolic,
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_ok();
        tracing::trace!(
            seconds = started.elapsed().as_secs_f64(),
            factored = self.factored,
            "cholesky factorisation"
        );
        self.factored
    }

    /// Solves the last factored system in place (the caller's order); false when there is no
    /// factorisation or the solution is not finite.
    pub fn solve(&mut self, b: &mut [f64]) -> bool {
        if !self.factored || b.len() != self.n {
            return false;
        }
        for (x, &o) in self.rhs.iter_mut().zip(&self.fwd) {
            *x = b[o];
        }
        let rhs = MatMut::from_column_major_slice_mut(&mut self.rhs, self.n, 1);
        let stack = MemStack::new(&mut self.scratch);
        supernodal::SupernodalLltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            rhs,
            Par::Seq,
            stack,
        );
        for (&x, &o) in self.rhs.iter().zip(&self.fwd) {
            b[o] = x;
        }
        b.iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The upper triangle of an SPD matrix over a `side` x `side` grid of nodes of `block`
    /// unknowns each, a node coupled to the nodes within `reach` steps (rows sorted): with
    /// 3 x 3 blocks and a reach of 2, the linked frames' stencil.
    fn grid(side: usize, reach: usize, block: usize) -> (usize, Vec<usize>, Vec<usize>, Vec<f64>) {
        let n = side * side * block;
        let (mut col_ptr, mut row_idx, mut values) = (vec![0], Vec::new(), Vec::new());
        let node = |i: usize| ((i / block) % side, (i / block) / side);
        for j in 0..n {
            let (jx, jy) = node(j);
            for i in 0..=j {
                let (ix, iy) = node(i);
                if i == j {
                    row_idx.push(i);
                    values.push(4.0 * ((2 * reach + 1) * (2 * reach + 1) * block) as f64);
                } else if ix.abs_diff(jx) <= reach && iy.abs_diff(jy) <= reach {
                    row_idx.push(i);
                    values.push(-1.0 - 0.1 * ((i + j) % 5) as f64);
                }
            }
            col_ptr.push(row_idx.len());
        }
        (n, col_ptr, row_idx, values)
    }

    /// The block pattern of `grid(side, reach, block)`'s upper triangle (one entry per block
    /// pair, the diagonal included), as the normal equations collect it.
    fn block_pattern(side: usize, reach: usize) -> (Vec<usize>, Vec<usize>) {
        let (nb, col_ptr, row_idx, _) = grid(side, reach, 1);
        assert_eq!(col_ptr.len(), nb + 1);
        (col_ptr, row_idx)
    }

    /// The scalar order of a block order (each block's unknowns kept together, in sequence).
    fn expand(order: &[usize], block: usize) -> Vec<usize> {
        order
            .iter()
            .flat_map(|&b| (0..block).map(move |k| block * b + k))
            .collect()
    }

    /// The matrix `(col_ptr, row_idx, values)` (upper triangle, original order) laid out as
    /// [`Cholesky::new`] takes it: the lower triangle in the order `fwd` (`inv` its inverse).
    fn lay_out(
        n: usize,
        (col_ptr, row_idx, values): (&[usize], &[usize], &[f64]),
        inv: &[usize],
    ) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
        let mut entries: Vec<(usize, usize, f64)> = Vec::new();
        for j in 0..n {
            for k in col_ptr[j]..col_ptr[j + 1] {
                let (a, b) = (inv[row_idx[k]], inv[j]);
                entries.push((a.min(b), a.max(b), values[k]));
            }
        }
        entries.sort_by_key(|&(c, r, _)| (c, r));
        let mut cp = vec![0usize; n + 1];
        for &(c, _, _) in &entries {
            cp[c + 1] += 1;
        }
        for c in 0..n {
            cp[c + 1] += cp[c];
        }
        let ri = entries.iter().map(|e| e.1).collect();
        let v = entries.iter().map(|e| e.2).collect();
        (cp, ri, v)
    }

    /// 32-bit indices.
    fn narrow(v: &[usize]) -> Vec<u32> {
        v.iter()
            .map(|&i| u32::try_from(i).expect("small"))
            .collect()
    }

    fn multiply(
        n: usize,
        col_ptr: &[usize],
        row_idx: &[usize],
        values: &[f64],
        x: &[f64],
    ) -> Vec<f64> {
        let mut y = vec![0.0; n];
        for j in 0..n {
            for k in col_ptr[j]..col_ptr[j + 1] {
                let i = row_idx[k];
                y[i] += values[k] * x[j];
                if i != j {
                    y[j] += values[k] * x[i];
                }
            }
        }
        y
    }

    /// Factors and solves `grid(side, reach, block)` in its blocks' minimum-degree order (or,
    /// with `natural`, in the grid's own order): the residual of the solution in the original
    /// order and the factor's number of values.
    fn solve_grid(side: usize, reach: usize, block: usize, natural: bool) -> (f64, usize) {
        let (n, col_ptr, row_idx, values) = grid(side, reach, block);
        let nb = n / block;
        let (fwd_blocks, inv_blocks) = if natural {
            ((0..nb).collect(), (0..nb).collect())
        } else {
            let (bp, bi) = block_pattern(side, reach);
            block_order(nb, &bp, &bi).expect("ordered")
        };
        let (fwd, inv) = (expand(&fwd_blocks, block), expand(&inv_blocks, block));
        let (cp, ri, v) = lay_out(n, (&col_ptr, &row_idx, &values), &inv);
        let mut c = Cholesky::new(narrow(&cp), narrow(&ri), fwd).expect("analysed");
        assert!(c.factor(&v), "side {side}: factored");
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut x = b.clone();
        assert!(c.solve(&mut x));
        let r = multiply(n, &col_ptr, &row_idx, &values, &x);
        let err = r
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        (err, c.factor.len())
    }

    #[test]
    fn a_dense_factorisation_costs_a_third_of_n_cubed_however_faer_splits_it() {
        // Every partition of a dense triangle into supernodes adds up to n^3 / 3.
        for n in [1usize, 2, 7, 40] {
            let mut cp = vec![0u32];
            let mut ri = Vec::new();
            for j in 0..n {
                ri.extend((j..n).map(|i| i as u32));
                cp.push(ri.len() as u32);
            }
            let chol = Cholesky::new(cp, ri, (0..n).collect()).expect("a dense pattern");
            let flops = factor_flops(&chol.symbolic);
            let expected = (n * n * n) as f64 / 3.0;
            assert!(
                (flops - expected).abs() <= 1e-9 * expected,
                "n {n}: {flops} against {expected}"
            );
        }
        // A diagonal matrix has no updates: a third per column, whatever faer merges, or more
        // when it merges columns into one dense supernode (the zeros it then factors count).
        let n = 50;
        let chol = Cholesky::new(
            (0..=n as u32).collect(),
            (0..n as u32).collect(),
            (0..n).collect(),
        )
        .expect("a diagonal pattern");
        let flops = factor_flops(&chol.symbolic);
        assert!(flops >= n as f64 / 3.0 - 1e-9, "{flops}");
        assert!(flops <= (n * n * n) as f64 / 3.0, "{flops}");
    }

    #[test]
    fn solves_small_and_large_patterns_in_the_callers_order() {
        for (side, reach, block) in [(1, 1, 1), (3, 1, 1), (12, 1, 1), (40, 1, 1), (4, 2, 3)] {
            for natural in [false, true] {
                let (err, _) = solve_grid(side, reach, block, natural);
                assert!(
                    err < 1e-10,
                    "side {side}, natural {natural}: residual {err}"
                );
            }
        }
    }

    /// The block order is a permutation that keeps the factor smaller than the grid's own
    /// (banded) order does once the grid is large enough for the order to matter.
    #[test]
    fn the_block_order_reduces_fill() {
        for side in [2, 5, 16] {
            let (bp, bi) = block_pattern(side, 2);
            let nb = side * side;
            let (fwd, inv) = block_order(nb, &bp, &bi).expect("ordered");
            assert!(
                fwd.iter().enumerate().all(|(k, &b)| inv[b] == k),
                "side {side}"
            );
            let (err, fill) = solve_grid(side, 2, 3, false);
            assert!(err < 1e-10, "side {side}: residual {err}");
            let (_, natural) = solve_grid(side, 2, 3, true);
            if side == 16 {
                assert!(
                    fill < natural,
                    "fill {fill} against {natural} in the grid's order"
                );
            }
        }
    }

    /// Malformed patterns and orders are refused, not trusted.
    #[test]
    fn malformed_patterns_are_refused() {
        // A 2 x 2 lower pattern: (0, 0), (1, 0), (1, 1).
        let good = || (vec![0, 2, 3], vec![0, 1, 1], vec![0, 1]);
        let (cp, ri, fwd) = good();
        assert!(Cholesky::new(narrow(&cp), narrow(&ri), fwd).is_some());
        type Case = (&'static str, Vec<usize>, Vec<usize>, Vec<usize>);
        let cases: Vec<Case> = vec![
            ("short pointers", vec![0, 2], vec![0, 1, 1], vec![0, 1]),
            (
                "pointers past the rows",
                vec![0, 2, 4],
                vec![0, 1, 1],
                vec![0, 1],
            ),
            ("falling pointers", vec![0, 3, 2], vec![0, 1, 1], vec![0, 1]),
            (
                "no diagonal first",
                vec![0, 2, 3],
                vec![1, 0, 1],
                vec![0, 1],
            ),
            (
                "a row out of range",
                vec![0, 2, 3],
                vec![0, 5, 1],
                vec![0, 1],
            ),
            ("upper entry", vec![0, 1, 3], vec![0, 0, 1], vec![0, 1]),
            ("repeated order", vec![0, 2, 3], vec![0, 1, 1], vec![1, 1]),
            (
                "order out of range",
                vec![0, 2, 3],
                vec![0, 1, 1],
                vec![0, 2],
            ),
        ];
        for (what, cp, ri, fwd) in cases {
            assert!(
                Cholesky::new(narrow(&cp), narrow(&ri), fwd).is_none(),
                "{what}"
            );
        }
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let (n, col_ptr, row_idx, mut values) = grid(5, 1, 1);
        let order: Vec<usize> = (0..n).collect();
        values[0] = -3.0;
        let (cp, ri, mut v) = lay_out(n, (&col_ptr, &row_idx, &values), &order);
        let mut c = Cholesky::new(narrow(&cp), narrow(&ri), order).expect("analysed");
        assert!(!c.factor(&v));
        let mut x = vec![1.0; n];
        assert!(!c.solve(&mut x), "no solve without a factorisation");
        v[0] += 39.0;
        assert!(c.factor(&v));
        assert!(!c.factor(&v[1..]), "values that do not fit the pattern");
        assert!(
            !c.solve(&mut x),
            "the failed factorisation is not solved with"
        );
    }
}
