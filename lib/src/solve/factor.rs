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

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering, factorize_symbolic_cholesky,
    simplicial, supernodal,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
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
    slot: Vec<usize>,
    /// The permuted values, the factor's values and the workspace, reused.
    values: Vec<f64>,
    factor: Vec<f64>,
    scratch: MemBuffer,
    /// The permuted right-hand side.
    rhs: Vec<f64>,
    /// Whether `factor` holds a successful factorisation of the last values.
    factored: bool,
}

impl Cholesky {
    /// The symbolic factorisation of the upper-triangular pattern `(col_ptr, row_idx)` of an
    /// `n x n` symmetric matrix (rows sorted within each column); `None` when faer cannot
    /// analyse it.
    pub fn new(n: usize, col_ptr: &[usize], row_idx: &[usize]) -> Option<Self> {
        let pattern =
            SymbolicSparseColMat::new_checked(n, n, col_ptr.to_vec(), None, row_idx.to_vec());
        let ordered = factorize_symbolic_cholesky(
            pattern.as_ref(),
            Side::Upper,
            SymmetricOrdering::Amd,
            Default::default(),
        )
        .ok()?;
        let (fwd, inv) = match ordered.perm() {
            Some(perm) => {
                let (f, i) = perm.arrays();
                (f.to_vec(), i.to_vec())
            }
            None => ((0..n).collect(), (0..n).collect()),
        };
        // Entry (i, j) of the original matrix is entry (inv[i], inv[j]) of the permuted one.
        let permuted = |lower: bool| {
            let mut entries: Vec<(usize, usize, usize)> = Vec::with_capacity(row_idx.len());
            for j in 0..n {
                for (k, &i) in row_idx
                    .iter()
                    .enumerate()
                    .take(col_ptr[j + 1])
                    .skip(col_ptr[j])
                {
                    let (a, b) = (inv[i], inv[j]);
                    let (lo, hi) = (a.min(b), a.max(b));
                    // (column, row, original slot)
                    entries.push(if lower { (lo, hi, k) } else { (hi, lo, k) });
                }
            }
            entries.sort_unstable();
            let mut cp = vec![0usize; n + 1];
            let mut ri = Vec::with_capacity(entries.len());
            let mut slot = vec![0usize; entries.len()];
            for (pos, &(c, r, k)) in entries.iter().enumerate() {
                cp[c + 1] += 1;
                ri.push(r);
                slot[k] = pos;
            }
            for c in 0..n {
                cp[c + 1] += cp[c];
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
            self.values[s] = v;
        }
        for (k, add) in shift {
            match self.slot.get(k) {
                Some(&s) => self.values[s] += add,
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

    #[test]
    fn solves_small_and_large_patterns_in_the_original_order() {
        let mut kinds = Vec::new();
        for (side, reach, block) in [(3, 1, 1), (12, 1, 1), (40, 1, 1), (4, 2, 3), (16, 2, 3)] {
            let (n, col_ptr, row_idx, values) = grid(side, reach, block);
            let mut c = Cholesky::new(n, &col_ptr, &row_idx).expect("analysed");
            kinds.push(matches!(
                c.symbolic.raw(),
                SymbolicCholeskyRaw::Supernodal(_)
            ));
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
            assert!(err < 1e-10, "side {side}: residual {err}");
        }
        assert!(kinds.contains(&true), "a supernodal case: {kinds:?}");
        assert!(kinds.contains(&false), "a simplicial case: {kinds:?}");
    }

    #[test]
    fn an_indefinite_matrix_is_refused() {
        let (n, col_ptr, row_idx, mut values) = grid(5, 1, 1);
        values[0] = -3.0;
        let mut c = Cholesky::new(n, &col_ptr, &row_idx).expect("analysed");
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
