//! Secant corrections of a Levenberg-Marquardt step: the curvature its Gauss-Newton matrix
//! lacks, learnt along the directions the step and its chord corrections moved.
//!
//! After a step, the fast solver corrects it by back-substitutions with the same factored
//! matrix `M` (`lm.rs`): each a step `-M^-1 g` at the new point. Where `M` is stiffer than the
//! energy (the bend rows' second-order terms are not in it), those corrections shorten
//! geometrically and the solve crawls along a valley (`docs/bench.md`, "Where a warm frame of
//! 10 224 modules goes"). Each move and the change of the gradient over it is a secant pair
//! `(s, y)` of the true energy; the limited-memory BFGS inverse built on them, with `M^-1` as
//! its start (Nocedal and Wright, *Numerical Optimization*, 2nd ed., algorithm 7.4), meets the
//! newest pair's secant equation `H y = s` and carries the older pairs through the BFGS
//! updates. The pairs of one step only are kept: the next step's matrix is assembled anew.
//! Written here rather than taken from a crate: the two-loop recursion is a dozen lines over
//! the solver's own factorisation, which the optimisation crates' L-BFGS (their own line
//! searches and start matrices) do not take.

/// Smallest curvature `y . s` of a recorded pair, relative to `|y| |s|`: a pair nearly
/// orthogonal (or of round-off size) would give `1 / (y . s)` without bound, and a move
/// without bound.
const MIN_CURVATURE: f64 = 1e-10;

/// One secant pair and its `1 / (y . s)`.
struct Pair {
    s: Vec<f64>,
    y: Vec<f64>,
    rho: f64,
}

/// The secant pairs of one step and its corrections.
#[derive(Default)]
pub(crate) struct Secant {
    pairs: Vec<Pair>,
    /// The last move, and the gradient where it started.
    last_move: Vec<f64>,
    last_gradient: Vec<f64>,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(a, b)| a * b).sum()
}

impl Secant {
    /// Forgets the pairs and starts from a move `scale * step` taken from a point whose
    /// gradient was `gradient`.
    pub(crate) fn start(&mut self, step: &[f64], scale: f64, gradient: &[f64]) {
        self.pairs.clear();
        self.last_move.clear();
        self.last_move.extend(step.iter().map(|s| s * scale));
        self.last_gradient.clear();
        self.last_gradient.extend_from_slice(gradient);
    }

    /// The next move from the point the last move reached, whose gradient is `gradient`:
    /// records the last move's pair (when its curvature `y . s` is positive, as BFGS needs,
    /// and not lost in round-off: above [`MIN_CURVATURE`] of `|y| |s|`), and returns
    /// `-H gradient`, where `resolve(q)` gives `-M^-1 q`. `None` when `resolve` fails or the
    /// move is not finite. The returned move is taken as the last one; a caller that rejects
    /// it ends the corrections.
    pub(crate) fn next(
        &mut self,
        gradient: &[f64],
        resolve: impl FnOnce(&[f64]) -> Option<Vec<f64>>,
    ) -> Option<Vec<f64>> {
        let y: Vec<f64> = gradient
            .iter()
            .zip(&self.last_gradient)
            .map(|(g, g0)| g - g0)
            .collect();
        let sy = dot(&y, &self.last_move);
        let scale = dot(&y, &y).sqrt() * dot(&self.last_move, &self.last_move).sqrt();
        if sy > MIN_CURVATURE * scale && (1.0 / sy).is_finite() {
            self.pairs.push(Pair {
                s: std::mem::take(&mut self.last_move),
                y,
                rho: 1.0 / sy,
            });
        }
        // The two-loop recursion: q = g less its components along the newest pairs' y, the
        // start matrix on q, then the pairs' s added back, oldest first.
        let mut q = gradient.to_vec();
        let mut alpha = vec![0.0; self.pairs.len()];
        for (a, pair) in alpha.iter_mut().zip(&self.pairs).rev() {
            *a = pair.rho * dot(&pair.s, &q);
            q.iter_mut().zip(&pair.y).for_each(|(q, y)| *q -= *a * y);
        }
        // `m` is -M^-1 q; it becomes -H g.
        let mut m = resolve(&q)?;
        for (a, pair) in alpha.iter().zip(&self.pairs) {
            let beta = -pair.rho * dot(&pair.y, &m);
            m.iter_mut()
                .zip(&pair.s)
                .for_each(|(m, s)| *m -= (a - beta) * s);
        }
        if !m.iter().all(|v| v.is_finite()) {
            return None;
        }
        self.last_move.clear();
        self.last_move.extend_from_slice(&m);
        self.last_gradient.clear();
        self.last_gradient.extend_from_slice(gradient);
        Some(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `-M^-1 q` for a diagonal `M`.
    fn diagonal(m: &[f64]) -> impl Fn(&[f64]) -> Option<Vec<f64>> + '_ {
        move |q| Some(q.iter().zip(m).map(|(q, m)| -q / m).collect())
    }

    #[test]
    fn without_pairs_the_move_is_the_start_matrix_step() {
        let m = [2.0, 4.0, 8.0];
        let mut s = Secant::default();
        // A move with no curvature (y . s = 0) is not recorded.
        s.start(&[0.0, 0.0, 0.0], 1.0, &[1.0, 1.0, 1.0]);
        let d = s.next(&[1.0, 1.0, 1.0], diagonal(&m)).unwrap();
        assert_eq!(d, vec![-0.5, -0.25, -0.125]);
    }

    #[test]
    fn the_inverse_meets_the_newest_secant_pair() {
        // A quadratic energy 1/2 x.A x (gradient A x) with a start matrix twice as stiff.
        let a = [[3.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 1.0]];
        let grad = |x: &[f64; 3]| [0, 1, 2].map(|i| (0..3).map(|j| a[i][j] * x[j]).sum::<f64>());
        let m = [6.0, 4.0, 2.0];
        let x0 = [1.0, -2.0, 0.5];
        let g0 = grad(&x0);
        let step = [0.3, 0.1, -0.2];
        let x1 = [0, 1, 2].map(|i| x0[i] + step[i]);
        let g1 = grad(&x1);
        let mut s = Secant::default();
        s.start(&step, 1.0, &g0);
        // Asked for the move that undoes the last gradient change, H y = s gives -step back.
        let y: Vec<f64> = (0..3).map(|i| g1[i] - g0[i]).collect();
        s.next(&g1, diagonal(&m)).unwrap();
        // `next` recorded the pair (step, y); the recursion is linear in its argument, so
        // run it on y with the same pairs (the second call adds no pair: its move is the
        // one just returned, and a zero gradient change has no curvature).
        s.last_move = vec![0.0; 3];
        s.last_gradient = y.clone();
        let d = s.next(&y, diagonal(&m)).unwrap();
        for i in 0..3 {
            assert!((d[i] + step[i]).abs() < 1e-12, "{d:?} against {step:?}");
        }
    }

    /// The dense BFGS inverse update `H+ = (I - rho s y^T) H (I - rho y s^T) + rho s s^T`,
    /// row-major `n x n`.
    fn bfgs_update(h: &[f64], s: &[f64], y: &[f64], n: usize) -> Vec<f64> {
        let rho = 1.0 / dot(s, y);
        let v = |i: usize, j: usize| f64::from(u8::from(i == j)) - rho * y[i] * s[j];
        let mut hv = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                hv[i * n + j] = (0..n).map(|k| h[i * n + k] * v(k, j)).sum();
            }
        }
        let mut out = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                out[i * n + j] =
                    (0..n).map(|k| v(k, i) * hv[k * n + j]).sum::<f64>() + rho * s[i] * s[j];
            }
        }
        out
    }

    #[test]
    fn two_pairs_give_the_dense_bfgs_inverse() {
        // A start matrix proportional to nothing, two moves with positive curvature, and a
        // gradient along none of them.
        let m = [2.0, 5.0, 0.5, 3.0];
        let n = m.len();
        let s1 = [0.3, -0.1, 0.2, 0.05];
        let g0 = [0.4, 0.1, -0.3, 0.2];
        let g1 = [0.7, -0.2, 0.1, 0.3];
        let g2 = [-0.2, 0.6, 0.4, -0.5];
        let mut secant = Secant::default();
        secant.start(&s1, 1.0, &g0);
        // The first call records (s1, g1 - g0) and returns the second move s2; the second
        // records (s2, g2 - g1) and returns -H2 g2.
        let s2 = secant.next(&g1, diagonal(&m)).expect("a move");
        let d = secant.next(&g2, diagonal(&m)).expect("a move");
        let y1: Vec<f64> = (0..n).map(|i| g1[i] - g0[i]).collect();
        let y2: Vec<f64> = (0..n).map(|i| g2[i] - g1[i]).collect();
        assert!(
            dot(&s1, &y1) > 0.0 && dot(&s2, &y2) > 0.0,
            "both pairs recorded"
        );
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            h[i * n + i] = 1.0 / m[i];
        }
        // Each move is -H g with the inverse updated by the pairs before it.
        let assert_move = |h: &[f64], g: &[f64], got: &[f64], which: &str| {
            for i in 0..n {
                let want = -(0..n).map(|k| h[i * n + k] * g[k]).sum::<f64>();
                assert!(
                    (got[i] - want).abs() < 1e-12,
                    "{which} move {got:?}, component {i}"
                );
            }
        };
        let h1 = bfgs_update(&h, &s1, &y1, n);
        assert_move(&h1, &g1, &s2, "second");
        let h2 = bfgs_update(&h1, &s2, &y2, n);
        assert_move(&h2, &g2, &d, "third");
    }

    #[test]
    fn a_pair_without_curvature_is_not_recorded_and_nothing_unbounded_comes_out() {
        let m = [1.0, 1.0];
        let mut secant = Secant::default();
        // y . s of round-off size against |y| |s|: the move is the start matrix's.
        secant.start(&[1.0, 0.0], 1.0, &[0.0, 0.0]);
        let d = secant.next(&[1e-300, 1.0], diagonal(&m)).expect("a move");
        assert_eq!(d, vec![-1e-300, -1.0]);
        // A start matrix that gives a non-finite move: no move.
        let mut secant = Secant::default();
        secant.start(&[1.0, 0.0], 1.0, &[0.0, 0.0]);
        assert!(
            secant
                .next(&[0.0, 1.0], |_| Some(vec![f64::NAN, 0.0]))
                .is_none()
        );
    }

    #[test]
    fn on_a_quadratic_the_corrections_converge_faster_than_the_start_matrix_alone() {
        // 1/2 x.A x with A diagonal and M = 4 A: plain corrections shrink the error by 3/4
        // each; with the step's pair the first correction is exact (the error lies along
        // the step).
        let a = [1.0, 3.0];
        let m = [4.0, 12.0];
        let grad = |x: &[f64]| vec![a[0] * x[0], a[1] * x[1]];
        let solve = |secant: bool| {
            let mut x = vec![1.0, 1.0];
            let mut s = Secant::default();
            let g = grad(&x);
            let step: Vec<f64> = diagonal(&m)(&g).unwrap();
            s.start(&step, 1.0, &g);
            x.iter_mut().zip(&step).for_each(|(x, d)| *x += d);
            for _ in 0..3 {
                let g = grad(&x);
                let d = if secant {
                    s.next(&g, diagonal(&m)).unwrap()
                } else {
                    diagonal(&m)(&g).unwrap()
                };
                x.iter_mut().zip(&d).for_each(|(x, d)| *x += d);
            }
            (x[0] * x[0] + x[1] * x[1]).sqrt()
        };
        let plain = solve(false);
        let secant = solve(true);
        assert!((plain - 0.75f64.powi(4) * 2f64.sqrt()).abs() < 1e-12);
        assert!(secant < 1e-10, "secant corrections left {secant}");
    }
}
