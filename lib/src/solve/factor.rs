//! The sparse Cholesky factorisation of a fixed symmetric pattern, in faer's fill-reducing
//! order, with the permutation applied to the pattern once instead of to the matrix at every
//! factorisation.
//!
//! faer's high-level `Llt` permutes the matrix (`permute_self_adjoint_to_unsorted`) and
//! allocates the factor and its workspace at every numeric factorisation: on the wall's
//! refinement that was 8 % of an iteration, as much as the supernodal factorisation's own
//! kernels there. Here the approximate-minimum-degree ordering faer would use is computed
//! once, the pattern is permuted into the triangle the chosen factorisation reads, and each
//! factorisation gathers the values through a precomputed slot map into buffers that live as
//! long as the pattern.
//!
//! The normal equations come in dense 3 x 3 blocks (one per particle pair). Their
//! minimum-degree order is found on the block pattern and kept block-wise (a ninth of the
//! scalar analysis's work; the scalar analysis's own supervariables are these blocks), and
//! the supernodal factorisation is then always chosen: faer's flop-ratio rule picked the
//! simplicial one for the wall's refinement in that order, 40 % slower per iteration.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky, simplicial, supernodal,
};
use faer::sparse::linalg::{SupernodalThreshold, amd};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// A symmetric pattern's Cholesky factorisation, symbolic part computed once.
pub(crate) struct Cholesky {
    n: usize,
    /// faer's symbolic factorisation with its ordering; only its raw (simplicial or
    /// supernodal) part is used, on the pattern permuted here.
    symbolic: SymbolicCholesky<usize>,
    /// `fwd[i]`: the original index of permuted index i.
    fwd: Vec<usize>,
    /// The permuted pattern (sorted rows in each column).
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// For each entry of the original upper-triangular values, its slot in the permuted ones.
    slot: Vec<u32>,
    /// The permuted values, the factor's values and the workspace, reused.
    values: Vec<f64>,
    factor: Vec<f64>,
    scratch: MemBuffer,
    /// The permuted right-hand side.
    rhs: Vec<f64>,
    /// Whether `factor` holds a successful factorisation of the last values.
    factored: bool,
}

/// The minimum-degree order of the block pattern of a scalar pattern made of dense
/// `block x block` blocks, expanded to the scalars (forward and inverse); `None` when the
/// last column of some block does not hold whole blocks or faer cannot order it. (The order
/// is a valid one for any pattern; only its quality assumes the blocks are dense.)
fn block_order(
    n: usize,
    col_ptr: &[usize],
    row_idx: &[usize],
    block: usize,
) -> Option<(Vec<usize>, Vec<usize>)> {
    let nb = n / block;
    // Block column J is read off scalar column block J + block - 1, which holds every row of
    // the blocks I <= J; the first row of each block names it.
    let mut bp = Vec::with_capacity(nb + 1);
    let mut bi = Vec::new();
    bp.push(0);
    for j in 0..nb {
        let c = block * j + block - 1;
        let rows = &row_idx[col_ptr[c]..col_ptr[c + 1]];
        if !rows.len().is_multiple_of(block) {
            return None;
        }
        for chunk in rows.chunks(block) {
            let b = chunk[0] / block;
            if chunk.iter().enumerate().any(|(k, &r)| r != block * b + k) || b > j {
                return None;
            }
            bi.push(b);
        }
        bp.push(bi.len());
    }
    let blocks = SymbolicSparseColMatRef::new_checked(nb, nb, &bp, None, &bi);
    // The ordering alone, as faer's symbolic analysis computes it (its elimination tree and
    // column counts of the block pattern would not be used).
    let (mut fwd_blocks, mut inv_blocks) = (vec![0usize; nb], vec![0usize; nb]);
    let mut scratch = MemBuffer::try_new(amd::order_scratch::<usize>(nb, bi.len())).ok()?;
    amd::order(
        &mut fwd_blocks,
        &mut inv_blocks,
        blocks,
        amd::Control::default(),
        MemStack::new(&mut scratch),
    )
    .ok()?;
    let expand = |order: &[usize]| -> Vec<usize> {
        order
            .iter()
            .flat_map(|&b| (0..block).map(move |k| block * b + k))
            .collect()
    };
    Some((expand(&fwd_blocks), expand(&inv_blocks)))
}

impl Cholesky {
    /// The symbolic factorisation of the upper-triangular pattern `(col_ptr, row_idx)` of an
    /// `n x n` symmetric matrix (rows sorted within each column); `None` when faer cannot
    /// analyse it. With `block > 1` the unknowns come in dense blocks of `block` consecutive
    /// indices (every entry of a block pair present, as in the normal equations' 3 x 3
    /// blocks): the minimum-degree order is then found on the blocks and kept block-wise,
    /// which is the order the scalar analysis finds up to ties (its supervariables are the
    /// blocks) at a ninth of its work and memory (180 MB at 10 224 modules).
    pub fn new(n: usize, col_ptr: &[usize], row_idx: &[usize], block: usize) -> Option<Self> {
        // The slot map is kept in 32 bits: a pattern with more entries would not fit in
        // memory with its factor anyway.
        if row_idx.len() >= u32::MAX as usize || col_ptr.len() != n + 1 {
            return None;
        }
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
        let block_order = (block > 1 && n.is_multiple_of(block))
            .then(|| block_order(n, col_ptr, row_idx, block))
            .flatten();
        let ordering = match &block_order {
            Some((fwd, inv)) => SymmetricOrdering::Custom(PermRef::new_checked(fwd, inv, n)),
            None => SymmetricOrdering::Amd,
        };
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: if block_order.is_some() {
                SupernodalThreshold::FORCE_SUPERNODAL
            } else {
                SupernodalThreshold::AUTO
            },
            ..Default::default()
        };
        let ordered = factorize_symbolic_cholesky(pattern, Side::Upper, ordering, params).ok()?;
        let blocked = block_order.is_some();
        drop(block_order);
        let (fwd, inv) = match ordered.perm() {
            Some(perm) => {
                let (f, i) = perm.arrays();
                (f.to_vec(), i.to_vec())
            }
            None => ((0..n).collect(), (0..n).collect()),
        };
        // Entry (i, j) of the original matrix is entry (inv[i], inv[j]) of the permuted one,
        // stored in column `lo` (lower triangle) or `hi` (upper). Placed by counting per
        // column, then each column's rows sorted: 16 bytes per entry at the peak (a sorted
        // list of (column, row, slot) triples took 40, 150 MB at 10 224 modules).
        let permuted = |lower: bool| {
            let place = |i: usize, j: usize| {
                let (a, b) = (inv[i], inv[j]);
                let (lo, hi) = (a.min(b), a.max(b));
                if lower { (lo, hi) } else { (hi, lo) }
            };
            let nnz = row_idx.len();
            let mut cp = vec![0usize; n + 1];
            for j in 0..n {
                for &i in &row_idx[col_ptr[j]..col_ptr[j + 1]] {
                    cp[place(i, j).0 + 1] += 1;
                }
            }
            for c in 0..n {
                cp[c + 1] += cp[c];
            }
            let mut next = cp.clone();
            let mut ri = vec![0usize; nnz];
            // The original slot of each permuted position.
            let mut origin = vec![0u32; nnz];
            for j in 0..n {
                for k in col_ptr[j]..col_ptr[j + 1] {
                    let (c, r) = place(row_idx[k], j);
                    ri[next[c]] = r;
                    origin[next[c]] = k as u32;
                    next[c] += 1;
                }
            }
            let mut column: Vec<(usize, u32)> = Vec::new();
            for c in 0..n {
                let (start, end) = (cp[c], cp[c + 1]);
                column.clear();
                column.extend((start..end).map(|p| (ri[p], origin[p])));
                column.sort_unstable();
                for (p, &(r, k)) in (start..end).zip(&column) {
                    ri[p] = r;
                    origin[p] = k;
                }
            }
            let mut slot = vec![0u32; nnz];
            for (p, &k) in origin.iter().enumerate() {
                slot[k as usize] = p as u32;
            }
            (cp, ri, slot)
        };
        // The triangle each factorisation reads of its (already permuted) input.
        let (side, req) = match ordered.raw() {
            SymbolicCholeskyRaw::Simplicial(raw) => (
                Side::Upper,
                simplicial::factorize_simplicial_numeric_llt_scratch::<usize, f64>(n)
                    .or(raw.solve_in_place_scratch::<f64>(1)),
            ),
            SymbolicCholeskyRaw::Supernodal(raw) => (
                Side::Lower,
                supernodal::factorize_supernodal_numeric_llt_scratch::<usize, f64>(
                    raw,
                    Par::Seq,
                    Default::default(),
                )
                .or(raw.solve_in_place_scratch::<f64>(1, Par::Seq)),
            ),
        };
        let (col_ptr, row_idx, slot) = permuted(side == Side::Lower);
        let scratch = MemBuffer::try_new(req).ok()?;
        let symbolic = ordered;
        tracing::debug!(
            n,
            entries = row_idx.len(),
            factor_values = symbolic.len_val(),
            block_order = blocked,
            supernodal = matches!(symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_)),
            "cholesky pattern"
        );
        Some(Self {
            n,
            factor: vec![0.0; symbolic.len_val()],
            symbolic,
            fwd,
            values: vec![0.0; row_idx.len()],
            col_ptr,
            row_idx,
            slot,
            scratch,
            rhs: vec![0.0; n],
            factored: false,
        })
    }

    /// Factors the matrix with these upper-triangular values (in the original pattern's
    /// order), each `(slot, add)` of `shift` added to its value (the damping on the diagonal);
    /// false when it is not positive definite.
    pub fn factor(
        &mut self,
        upper_values: &[f64],
        shift: impl IntoIterator<Item = (usize, f64)>,
    ) -> bool {
        self.factored = false;
        if upper_values.len() != self.slot.len() {
            return false;
        }
        for (&s, &v) in self.slot.iter().zip(upper_values) {
            self.values[s as usize] = v;
        }
        for (k, add) in shift {
            match self.slot.get(k) {
                Some(&s) => self.values[s as usize] += add,
                None => return false,
            }
        }
        // SAFETY: the permuted pattern was built in `new` with sorted, in-bounds rows and
        // monotone column pointers, and has not changed since.
        let pattern = unsafe {
            SymbolicSparseColMatRef::new_unchecked(
                self.n,
                self.n,
                &self.col_ptr,
                None,
                &self.row_idx,
            )
        };
        let mat = SparseColMatRef::new(pattern, &self.values);
        let stack = MemStack::new(&mut self.scratch);
        let regularization = LltRegularization::default();
        self.factored = match self.symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(raw) => simplicial::factorize_simplicial_numeric_llt(
                &mut self.factor,
                mat,
                regularization,
                raw,
                stack,
            )
            .is_ok(),
            SymbolicCholeskyRaw::Supernodal(raw) => supernodal::factorize_supernodal_numeric_llt(
                &mut self.factor,
                mat,
                regularization,
                raw,
                Par::Seq,
                stack,
                Default::default(),
            )
            .is_ok(),
        };
        self.factored
    }

    /// Solves the last factored system in place (original order); false when there is no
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
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(raw) => simplicial::SimplicialLltRef::new(
                raw,
                &self.factor,
            )
            .solve_in_place_with_conj(Conj::No, rhs, Par::Seq, stack),
            SymbolicCholeskyRaw::Supernodal(raw) => supernodal::SupernodalLltRef::new(
                raw,
                &self.factor,
            )
            .solve_in_place_with_conj(Conj::No, rhs, Par::Seq, stack),
        }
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
    /// 3 x 3 blocks and a reach of 2 (the linked frames' stencil), dense enough for faer to
    /// pick its supernodal factorisation.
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

    /// Factors and solves `grid(side, reach, block)` analysed with `analysis_block`; the
    /// residual of the solution in the original order, and whether faer's supernodal
    /// factorisation was used.
    fn solve_grid(side: usize, reach: usize, block: usize, analysis_block: usize) -> (f64, bool) {
        let (n, col_ptr, row_idx, values) = grid(side, reach, block);
        let mut c = Cholesky::new(n, &col_ptr, &row_idx, analysis_block).expect("analysed");
        let supernodal = matches!(c.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_));
        assert!(c.factor(&values, []), "side {side}: factored");
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut x = b.clone();
        assert!(c.solve(&mut x));
        let r = multiply(n, &col_ptr, &row_idx, &values, &x);
        let err = r
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        (err, supernodal)
    }

    #[test]
    fn solves_small_and_large_patterns_in_the_original_order() {
        let mut kinds = Vec::new();
        for (side, reach, block) in [(3, 1, 1), (12, 1, 1), (40, 1, 1), (4, 2, 3), (16, 2, 3)] {
            let (err, supernodal) = solve_grid(side, reach, block, 1);
            assert!(err < 1e-10, "side {side}: residual {err}");
            kinds.push(supernodal);
        }
        assert!(kinds.contains(&true), "a supernodal case: {kinds:?}");
        assert!(kinds.contains(&false), "a simplicial case: {kinds:?}");
    }

    /// A pattern of dense 3 x 3 blocks analysed block-wise: the order keeps each block's
    /// three unknowns together and in sequence, the factorisation is supernodal, and the
    /// solution is the same system's.
    #[test]
    fn block_patterns_are_ordered_by_blocks() {
        for side in [2, 5, 16] {
            let (n, col_ptr, row_idx, _) = grid(side, 2, 3);
            let (fwd, inv) = block_order(n, &col_ptr, &row_idx, 3).expect("block-dense");
            for k in 0..n / 3 {
                let b = fwd[3 * k];
                assert_eq!(b % 3, 0, "side {side}: a block starts a triple");
                assert_eq!([fwd[3 * k + 1], fwd[3 * k + 2]], [b + 1, b + 2]);
            }
            assert!(fwd.iter().enumerate().all(|(k, &i)| inv[i] == k));
            let (err, supernodal) = solve_grid(side, 2, 3, 3);
            assert!(err < 1e-10, "side {side}: residual {err}");
            assert!(supernodal, "side {side}: supernodal");
        }
    }

    /// A pattern that is not made of dense blocks is not ordered block-wise: faer's own
    /// analysis runs, and the system is still solved.
    #[test]
    fn a_pattern_without_blocks_falls_back_to_scalar_order() {
        // 12 x 12 nodes of one unknown: 144 unknowns, divisible by 3 but not block-dense.
        let (n, col_ptr, row_idx, _) = grid(12, 1, 1);
        assert_eq!(n % 3, 0);
        assert!(block_order(n, &col_ptr, &row_idx, 3).is_none());
        let (err, _) = solve_grid(12, 1, 1, 3);
        assert!(err < 1e-10, "residual {err}");
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let (n, col_ptr, row_idx, mut values) = grid(5, 1, 1);
        values[0] = -3.0;
        let mut c = Cholesky::new(n, &col_ptr, &row_idx, 1).expect("analysed");
        assert!(!c.factor(&values, []));
        let mut x = vec![1.0; n];
        assert!(!c.solve(&mut x), "no solve without a factorisation");
        // The shift lands on its entry: the first diagonal entry (slot 0) made positive again.
        assert!(c.factor(&values, [(0, 39.0)]));
        assert!(
            !c.factor(&values, [(values.len(), 39.0)]),
            "a slot outside the pattern"
        );
    }
}
