//! Natural cubic splines through member polylines, with chord-length parameters on [0, 1].

use crate::error::{Error, Result};
use crate::surface::bspline::BSplineCurve;
use crate::surface::vec3::{add, dist, lerp, scale, sub};

/// Points closer than this (in metres) to their predecessor are dropped before fitting: a
/// repeated point would give a zero-length parameter interval.
pub const DUPLICATE_POINT_TOLERANCE: f64 = 1e-12;

/// A natural cubic spline (second derivative zero at both ends) through a polyline, with
/// chord-length parameters scaled to [0, 1]. Each span is kept as a cubic Bézier segment, so
/// evaluation is exact de Casteljau and the conversion to a B-spline is exact.
#[derive(Clone, Debug, PartialEq)]
pub struct NaturalSpline {
    /// Parameter breaks `0 = t_0 < t_1 < ... < t_n = 1`, one per kept polyline point.
    breaks: Vec<f64>,
    /// Bézier control points of span k, over `[breaks[k], breaks[k + 1]]`.
    segments: Vec<[[f64; 3]; 4]>,
}

impl NaturalSpline {
    /// Fits the natural cubic spline through `points` (at least two distinct points).
    /// `what` names the polyline in errors, e.g. "member 4".
    pub fn fit(points: &[[f64; 3]], what: &str) -> Result<Self> {
        if let Some(k) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::invalid(
                format!("{what} point {k}"),
                "coordinate is not finite",
            ));
        }
        let mut pts: Vec<[f64; 3]> = Vec::with_capacity(points.len());
        for p in points {
            if pts
                .last()
                .is_none_or(|q| dist(*q, *p) > DUPLICATE_POINT_TOLERANCE)
            {
                pts.push(*p);
            }
        }
        if pts.len() < 2 {
            return Err(Error::invalid(
                what,
                format!(
                    "polyline of {} points has no length: a spline needs two distinct points",
                    points.len()
                ),
            ));
        }
        let n = pts.len() - 1;
        let mut t = vec![0.0; n + 1];
        for i in 1..=n {
            t[i] = t[i - 1] + dist(pts[i - 1], pts[i]);
        }
        let total = t[n];
        if !total.is_finite() {
            return Err(Error::invalid(
                what,
                "polyline is too long: its length is not a finite number of metres",
            ));
        }
        let mut breaks: Vec<f64> = t.iter().map(|x| x / total).collect();
        breaks[n] = 1.0;
        let h: Vec<f64> = (0..n).map(|i| breaks[i + 1] - breaks[i]).collect();
        if let Some(i) = h.iter().position(|&x| x.is_nan() || x <= 0.0) {
            return Err(Error::invalid(
                format!("{what} point {}", i + 1),
                "parameter interval collapsed (points too close for chord-length parameters)",
            ));
        }
        let m = second_derivatives(&pts, &h);
        let segments = (0..n)
            .map(|i| {
                let chord = scale(sub(pts[i + 1], pts[i]), 1.0 / h[i]);
                // Derivatives at the span's ends from the second derivatives m[i], m[i + 1].
                let d0 = sub(chord, scale(add(scale(m[i], 2.0), m[i + 1]), h[i] / 6.0));
                let d1 = add(chord, scale(add(m[i], scale(m[i + 1], 2.0)), h[i] / 6.0));
                [
                    pts[i],
                    add(pts[i], scale(d0, h[i] / 3.0)),
                    sub(pts[i + 1], scale(d1, h[i] / 3.0)),
                    pts[i + 1],
                ]
            })
            .collect();
        Ok(NaturalSpline { breaks, segments })
    }

    /// The parameter breaks (one per kept polyline point), from 0 to 1.
    pub fn breaks(&self) -> &[f64] {
        &self.breaks
    }

    /// The Bézier control points of each span.
    pub fn segments(&self) -> &[[[f64; 3]; 4]] {
        &self.segments
    }

    /// The span holding `t` and the local parameter in it; `t` is clamped to [0, 1] (a `t`
    /// that is not a number is taken as 0).
    fn locate(&self, t: f64) -> (usize, f64) {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let n = self.segments.len();
        // Last break <= t, limited to the last span.
        let k = self.breaks[1..n].partition_point(|&b| b <= t);
        let (a, b) = (self.breaks[k], self.breaks[k + 1]);
        (k, (t - a) / (b - a))
    }

    /// The point at parameter `t` (clamped to [0, 1]; not a number: 0).
    pub fn eval(&self, t: f64) -> [f64; 3] {
        let (k, s) = self.locate(t);
        let b = &self.segments[k];
        let q = [
            lerp(b[0], b[1], s),
            lerp(b[1], b[2], s),
            lerp(b[2], b[3], s),
        ];
        let r = [lerp(q[0], q[1], s), lerp(q[1], q[2], s)];
        lerp(r[0], r[1], s)
    }

    /// The first derivative with respect to `t` (clamped to [0, 1]; not a number: 0).
    pub fn derivative(&self, t: f64) -> [f64; 3] {
        let (k, s) = self.locate(t);
        let b = &self.segments[k];
        let h = self.breaks[k + 1] - self.breaks[k];
        let d = [sub(b[1], b[0]), sub(b[2], b[1]), sub(b[3], b[2])];
        let q = [lerp(d[0], d[1], s), lerp(d[1], d[2], s)];
        scale(lerp(q[0], q[1], s), 3.0 / h)
    }

    /// The same curve run backwards: `reversed().eval(t) == eval(1 - t)` up to rounding.
    pub fn reversed(&self) -> Self {
        let breaks = self.breaks.iter().rev().map(|b| 1.0 - b).collect();
        let segments = self
            .segments
            .iter()
            .rev()
            .map(|s| [s[3], s[2], s[1], s[0]])
            .collect();
        NaturalSpline { breaks, segments }
    }

    /// The exact B-spline form: degree 3, clamped, one simple interior knot per inner break
    /// (the natural spline is C2, so simple knots are exact). Control points are the blossoms
    /// of the Bézier pieces at three consecutive knots.
    pub fn to_bspline(&self) -> BSplineCurve {
        let n = self.segments.len();
        let mut knots = vec![0.0; 4];
        knots.extend_from_slice(&self.breaks[1..n]);
        knots.extend_from_slice(&[1.0; 4]);
        let control = (0..n + 3)
            .map(|j| {
                // Span index (in the knot vector) of a Bézier piece covering d_j's support;
                // spans 3 ..= n + 2 are the n segments.
                let seg = j.saturating_sub(1).min(n - 1);
                let (a, b) = (self.breaks[seg], self.breaks[seg + 1]);
                let local = |x: f64| (x - a) / (b - a);
                blossom(
                    &self.segments[seg],
                    [
                        local(knots[j + 1]),
                        local(knots[j + 2]),
                        local(knots[j + 3]),
                    ],
                )
            })
            .collect();
        BSplineCurve {
            degree: 3,
            knots,
            control,
        }
    }
}

/// The blossom (polar form) of a cubic Bézier segment at three local parameters.
fn blossom(b: &[[f64; 3]; 4], s: [f64; 3]) -> [f64; 3] {
    let q = [
        lerp(b[0], b[1], s[0]),
        lerp(b[1], b[2], s[0]),
        lerp(b[2], b[3], s[0]),
    ];
    let r = [lerp(q[0], q[1], s[1]), lerp(q[1], q[2], s[1])];
    lerp(r[0], r[1], s[2])
}

/// Second derivatives of the natural cubic spline at its breaks (zero at both ends), from the
/// tridiagonal system solved by the Thomas algorithm (diagonally dominant, so no pivoting).
fn second_derivatives(p: &[[f64; 3]], h: &[f64]) -> Vec<[f64; 3]> {
    let n = h.len();
    let mut m = vec![[0.0; 3]; n + 1];
    if n < 2 {
        return m;
    }
    // Unknowns m[1..n]; row i: h[i-1] m[i-1] + 2(h[i-1] + h[i]) m[i] + h[i] m[i+1] = r[i].
    let rows = n - 1;
    let mut diag = vec![0.0; rows];
    let mut upper = vec![0.0; rows];
    let mut rhs = vec![[0.0; 3]; rows];
    for r in 0..rows {
        let i = r + 1;
        diag[r] = 2.0 * (h[i - 1] + h[i]);
        upper[r] = h[i];
        let s1 = scale(sub(p[i + 1], p[i]), 1.0 / h[i]);
        let s0 = scale(sub(p[i], p[i - 1]), 1.0 / h[i - 1]);
        rhs[r] = scale(sub(s1, s0), 6.0);
    }
    for r in 1..rows {
        let lower = h[r]; // h[i-1] with i = r + 1
        let w = lower / diag[r - 1];
        diag[r] -= w * upper[r - 1];
        rhs[r] = sub(rhs[r], scale(rhs[r - 1], w));
    }
    let mut x = vec![[0.0; 3]; rows];
    x[rows - 1] = scale(rhs[rows - 1], 1.0 / diag[rows - 1]);
    for r in (0..rows - 1).rev() {
        x[r] = scale(sub(rhs[r], scale(x[r + 1], upper[r])), 1.0 / diag[r]);
    }
    m[1..n].copy_from_slice(&x);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_polyline_whose_length_overflows_is_refused() {
        let err = NaturalSpline::fit(&[[0.0; 3], [1e200, 0.0, 0.0], [1e200, 1e200, 0.0]], "m")
            .unwrap_err();
        assert!(err.to_string().contains("too long"), "{err}");
    }

    fn arc(n: usize) -> Vec<[f64; 3]> {
        (0..=n)
            .map(|i| {
                let a = i as f64 / n as f64 * 1.2;
                [a.cos(), a.sin(), 0.1 * a * a]
            })
            .collect()
    }

    #[test]
    fn interpolates_every_point_and_is_natural() {
        let pts = arc(7);
        let s = NaturalSpline::fit(&pts, "member 0").unwrap();
        for (p, &t) in pts.iter().zip(s.breaks()) {
            assert!(dist(s.eval(t), *p) < 1e-14, "misses {p:?}");
        }
        // Second derivative at the ends: 6 (b0 - 2 b1 + b2) / h^2 must vanish.
        let seg = &s.segments()[0];
        let dd = add(sub(seg[0], scale(seg[1], 2.0)), seg[2]);
        assert!(dd.iter().all(|c| c.abs() < 1e-14), "{dd:?}");
        let seg = s.segments().last().unwrap();
        let dd = add(sub(seg[3], scale(seg[2], 2.0)), seg[1]);
        assert!(dd.iter().all(|c| c.abs() < 1e-14), "{dd:?}");
    }

    #[test]
    fn is_c2_at_breaks() {
        let s = NaturalSpline::fit(&arc(6), "m").unwrap();
        for k in 0..s.segments().len() - 1 {
            let (a, b) = (&s.segments()[k], &s.segments()[k + 1]);
            let (ha, hb) = (
                s.breaks[k + 1] - s.breaks[k],
                s.breaks[k + 2] - s.breaks[k + 1],
            );
            let d_a = scale(sub(a[3], a[2]), 3.0 / ha);
            let d_b = scale(sub(b[1], b[0]), 3.0 / hb);
            assert!(dist(d_a, d_b) < 1e-12);
            let dd_a = scale(add(sub(a[3], scale(a[2], 2.0)), a[1]), 6.0 / (ha * ha));
            let dd_b = scale(add(sub(b[0], scale(b[1], 2.0)), b[2]), 6.0 / (hb * hb));
            assert!(dist(dd_a, dd_b) < 1e-9, "{dd_a:?} {dd_b:?}");
        }
    }

    #[test]
    fn two_points_give_a_line_and_duplicates_are_dropped() {
        let s = NaturalSpline::fit(&[[0.0; 3], [0.0; 3], [2.0, 0.0, 0.0]], "m").unwrap();
        assert_eq!(s.segments().len(), 1);
        assert!(dist(s.eval(0.25), [0.5, 0.0, 0.0]) < 1e-15);
        assert!(dist(s.derivative(0.7), [2.0, 0.0, 0.0]) < 1e-14);
    }

    #[test]
    fn bad_polylines_are_errors_naming_the_member() {
        let e = NaturalSpline::fit(&[[1.0; 3], [1.0; 3]], "member 3").unwrap_err();
        assert!(e.to_string().contains("member 3"), "{e}");
        let e = NaturalSpline::fit(&[[1.0; 3], [f64::NAN, 0.0, 0.0]], "member 5").unwrap_err();
        assert!(e.to_string().contains("member 5 point 1"), "{e}");
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let s = NaturalSpline::fit(&arc(5), "m").unwrap();
        for &t in &[0.1, 0.33, 0.5, 0.77, 0.9] {
            let h = 1e-6;
            let fd = scale(sub(s.eval(t + h), s.eval(t - h)), 0.5 / h);
            assert!(dist(fd, s.derivative(t)) < 1e-6);
        }
    }

    #[test]
    fn reversed_runs_backwards() {
        let s = NaturalSpline::fit(&arc(5), "m").unwrap();
        let r = s.reversed();
        for i in 0..=20 {
            let t = i as f64 / 20.0;
            assert!(dist(r.eval(t), s.eval(1.0 - t)) < 1e-14);
        }
    }

    #[test]
    fn bspline_form_is_exact() {
        let s = NaturalSpline::fit(&arc(9), "m").unwrap();
        let b = s.to_bspline();
        assert_eq!(b.control.len(), s.segments().len() + 3);
        assert_eq!(b.knots.len(), b.control.len() + 4);
        let mut worst: f64 = 0.0;
        for i in 0..=1000 {
            let t = i as f64 / 1000.0;
            worst = worst.max(dist(b.eval(t), s.eval(t)));
        }
        assert!(worst < 1e-13, "B-spline differs from spline by {worst}");
    }
}
