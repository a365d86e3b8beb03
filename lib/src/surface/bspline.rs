//! Non-rational B-spline curves and tensor-product surfaces with clamped knot vectors:
//! evaluation, knot insertion and knot-vector merging, all in f64.

use crate::error::{Error, Result};
use crate::surface::vec3::{add, lerp, scale, sub};

/// A non-rational B-spline curve: `knots.len() == control.len() + degree + 1`, clamped
/// (the first and last knots repeated `degree + 1` times), parameter range
/// `[knots[degree], knots[control.len()]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct BSplineCurve {
    /// Polynomial degree (3 for member curves).
    pub degree: usize,
    /// Full knot vector (as IGES and STEP store it), non-decreasing.
    pub knots: Vec<f64>,
    /// Control points, in metres.
    pub control: Vec<[f64; 3]>,
}

/// The knot span holding `t`: the largest `k` in `degree ..= count - 1` with
/// `knots[k] <= t`, where `count` is the number of control points.
fn find_span(knots: &[f64], degree: usize, count: usize, t: f64) -> usize {
    let last = count - 1;
    if t >= knots[last + 1] {
        // t at (or past) the end: the last non-empty span.
        let mut k = last;
        while k > degree && knots[k] >= knots[k + 1] {
            k -= 1;
        }
        return k;
    }
    let k = knots[degree + 1..=last + 1].partition_point(|&u| u <= t) + degree;
    k.clamp(degree, last)
}

/// De Boor's algorithm over `degree + 1` points picked by `point(i)`.
fn de_boor(
    knots: &[f64],
    degree: usize,
    count: usize,
    t: f64,
    point: impl Fn(usize) -> [f64; 3],
) -> [f64; 3] {
    let p = degree;
    let t = t.clamp(knots[p], knots[count]);
    let k = find_span(knots, p, count, t);
    let mut d: Vec<[f64; 3]> = (0..=p).map(|j| point(j + k - p)).collect();
    for r in 1..=p {
        for j in (r..=p).rev() {
            let i = j + k - p;
            let denom = knots[i + p + 1 - r] - knots[i];
            let a = if denom > 0.0 {
                (t - knots[i]) / denom
            } else {
                0.0
            };
            d[j] = lerp(d[j - 1], d[j], a);
        }
    }
    d[p]
}

/// Boehm's insertion of knot `t` once into `(knots, control)` of degree `p`.
fn insert_into(knots: &mut Vec<f64>, control: &mut Vec<[f64; 3]>, p: usize, t: f64) {
    let n = control.len();
    let k = find_span(knots, p, n, t);
    let mut out = Vec::with_capacity(n + 1);
    for i in 0..=n {
        if i + p <= k {
            out.push(control[i]);
        } else if i > k {
            out.push(control[i - 1]);
        } else {
            let a = (t - knots[i]) / (knots[i + p] - knots[i]);
            out.push(lerp(control[i - 1], control[i], a));
        }
    }
    knots.insert(k + 1, t);
    *control = out;
}

/// Refuses knots to insert into a curve of `degree` over `knots` that are not finite, lie
/// outside its parameter range `[knots[degree], knots[knots.len() - 1 - degree]]`, or would
/// repeat a knot more than `degree` times inside the range or `degree + 1` times at its ends
/// (either would leave a knot vector that is not a clamped curve's), after checking the
/// curve's own knots for `count` control points.
fn check_insertions(knots: &[f64], degree: usize, count: usize, insert: &[f64]) -> Result<()> {
    check_knots(knots, degree, count, "knot insertion: the curve")?;
    let (lo, hi) = (knots[degree], knots[knots.len() - 1 - degree]);
    if let Some(t) = insert.iter().find(|t| !(lo..=hi).contains(*t)) {
        return Err(Error::invalid(
            "knot insertion",
            format!("knot {t} is not a number within the curve's parameter range [{lo}, {hi}]"),
        ));
    }
    for &t in insert {
        let times = knots.iter().chain(insert).filter(|&&k| k == t).count();
        let most = if t == lo || t == hi {
            degree + 1
        } else {
            degree
        };
        if times > most {
            return Err(Error::invalid(
                "knot insertion",
                format!(
                    "knot {t} would be repeated {times} times, more than the {most} a curve of \
                     degree {degree} holds there"
                ),
            ));
        }
    }
    Ok(())
}

/// The knots of `target` missing from `source`, counting multiplicity; an error when `source`
/// holds a knot that `target` lacks (then `target` is not a refinement).
fn knots_to_insert(source: &[f64], target: &[f64]) -> Result<Vec<f64>> {
    let (mut i, mut j) = (0, 0);
    let mut missing = Vec::new();
    while j < target.len() {
        if i < source.len() && source[i] == target[j] {
            i += 1;
            j += 1;
        } else if i < source.len() && source[i] < target[j] {
            return Err(Error::invalid(
                "knot refinement",
                format!("target knot vector lacks knot {}", source[i]),
            ));
        } else {
            missing.push(target[j]);
            j += 1;
        }
    }
    if i < source.len() {
        return Err(Error::invalid(
            "knot refinement",
            format!("target knot vector lacks knot {}", source[i]),
        ));
    }
    Ok(missing)
}

/// The union of two non-decreasing knot vectors, each knot with its larger multiplicity (exact
/// comparison: knots that differ by rounding stay distinct, which knot insertion handles).
pub fn merge_knots(a: &[f64], b: &[f64]) -> Vec<f64> {
    let (mut i, mut j) = (0, 0);
    let mut out = Vec::with_capacity(a.len() + b.len());
    while i < a.len() || j < b.len() {
        if j == b.len() || (i < a.len() && a[i] < b[j]) {
            out.push(a[i]);
            i += 1;
        } else if i == a.len() || b[j] < a[i] {
            out.push(b[j]);
            j += 1;
        } else {
            out.push(a[i]);
            i += 1;
            j += 1;
        }
    }
    out
}

impl BSplineCurve {
    /// Checks the knot count, that knots are finite and non-decreasing, and that control
    /// points are finite.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.degree == 0 || self.control.len() <= self.degree {
            return Err(Error::invalid(
                what,
                format!(
                    "degree {} needs more than {} control points",
                    self.degree,
                    self.control.len()
                ),
            ));
        }
        check_knots(&self.knots, self.degree, self.control.len(), what)?;
        if self.control.iter().flatten().any(|c| !c.is_finite()) {
            return Err(Error::invalid(what, "control point is not finite"));
        }
        Ok(())
    }

    /// The point at `t`, clamped to the parameter range.
    ///
    /// # Panics
    ///
    /// When the curve's shape is not one [`BSplineCurve::validate`] accepts: no control
    /// points beyond the degree, a knot count other than `control.len() + degree + 1`, or an
    /// empty or non-finite parameter range (the library's own curves always pass; one built by
    /// hand should be validated first, which also checks every knot and control point).
    pub fn eval(&self, t: f64) -> [f64; 3] {
        assert_evaluable(&self.knots, self.degree, self.control.len(), "curve");
        de_boor(&self.knots, self.degree, self.control.len(), t, |i| {
            self.control[i]
        })
    }

    /// Inserts knot `t` once (shape unchanged). Refuses, leaving the curve as it was, a curve
    /// whose knots are not valid for its control points, or a `t` that is not a number within
    /// its parameter range.
    pub fn insert_knot(&mut self, t: f64) -> Result<()> {
        check_insertions(&self.knots, self.degree, self.control.len(), &[t])?;
        insert_into(&mut self.knots, &mut self.control, self.degree, t);
        Ok(())
    }

    /// Inserts knots until the knot vector equals `target` (which must contain every knot
    /// of this curve's, with at least its multiplicity, and nothing outside its parameter
    /// range). On an error the curve is left as it was.
    pub fn refine_to(&mut self, target: &[f64]) -> Result<()> {
        let missing = knots_to_insert(&self.knots, target)?;
        check_insertions(&self.knots, self.degree, self.control.len(), &missing)?;
        for t in missing {
            insert_into(&mut self.knots, &mut self.control, self.degree, t);
        }
        Ok(())
    }

    /// The same curve run backwards over the mirrored knot vector `a + b - u` (a curve with
    /// no knots, which is no curve, is returned as it is).
    pub fn reversed(&self) -> Self {
        let (Some(&a), Some(&b)) = (self.knots.first(), self.knots.last()) else {
            return self.clone();
        };
        BSplineCurve {
            degree: self.degree,
            knots: self.knots.iter().rev().map(|u| a + b - u).collect(),
            control: self.control.iter().rev().copied().collect(),
        }
    }
}

/// Panics, naming what is wrong, unless de Boor's algorithm can index `knots` for `count`
/// control points of `degree` and clamp to a parameter range: the O(1) part of
/// [`check_knots`], so that evaluation in a tessellation loop stays cheap.
fn assert_evaluable(knots: &[f64], degree: usize, count: usize, what: &str) {
    assert!(
        degree > 0 && count > degree,
        "B-spline {what}: degree {degree} needs more than {count} control points"
    );
    assert!(
        knots.len() == count + degree + 1,
        "B-spline {what}: {} knots for {count} control points of degree {degree}; {} needed",
        knots.len(),
        count + degree + 1
    );
    // Also false for a NaN end: `f64::clamp` would panic without a message.
    assert!(
        knots[degree] < knots[count] && knots[degree].is_finite() && knots[count].is_finite(),
        "B-spline {what}: parameter range [{}, {}] is empty or not finite",
        knots[degree],
        knots[count]
    );
}

/// Checks a clamped knot vector's length, finiteness and order.
fn check_knots(knots: &[f64], degree: usize, count: usize, what: &str) -> Result<()> {
    if knots.len() != count + degree + 1 {
        return Err(Error::invalid(
            what,
            format!(
                "{} knots for {count} control points of degree {degree}; {} needed",
                knots.len(),
                count + degree + 1
            ),
        ));
    }
    if knots.iter().any(|k| !k.is_finite()) || knots.windows(2).any(|w| w[0] > w[1]) {
        return Err(Error::invalid(
            what,
            "knots are not finite and non-decreasing",
        ));
    }
    if knots[degree] >= knots[count] {
        return Err(Error::invalid(what, "parameter range is empty"));
    }
    Ok(())
}

/// A non-rational tensor-product B-spline surface. Control point `(i, j)` (u index i, v
/// index j) is `control[j * count_u + i]`: u runs fastest, as in IGES entity 128.
#[derive(Clone, Debug, PartialEq)]
pub struct BSplineSurface {
    /// Degree in u.
    pub degree_u: usize,
    /// Degree in v.
    pub degree_v: usize,
    /// Full knot vector in u.
    pub knots_u: Vec<f64>,
    /// Full knot vector in v.
    pub knots_v: Vec<f64>,
    /// Number of control points along u.
    pub count_u: usize,
    /// Number of control points along v.
    pub count_v: usize,
    /// Control points, u fastest, in metres.
    pub control: Vec<[f64; 3]>,
}

impl BSplineSurface {
    /// Checks both knot vectors against the degrees and counts, and the control net's size.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.degree_u == 0
            || self.degree_v == 0
            || self.count_u <= self.degree_u
            || self.count_v <= self.degree_v
        {
            return Err(Error::invalid(
                what,
                "control net too small for its degrees",
            ));
        }
        check_knots(&self.knots_u, self.degree_u, self.count_u, what)?;
        check_knots(&self.knots_v, self.degree_v, self.count_v, what)?;
        if self.control.len() != self.count_u * self.count_v {
            return Err(Error::invalid(
                what,
                format!(
                    "{} control points for a {} x {} net",
                    self.control.len(),
                    self.count_u,
                    self.count_v
                ),
            ));
        }
        if self.control.iter().flatten().any(|c| !c.is_finite()) {
            return Err(Error::invalid(what, "control point is not finite"));
        }
        Ok(())
    }

    /// The point at `(u, v)`, each clamped to its parameter range.
    ///
    /// # Panics
    ///
    /// When the surface's shape is not one [`BSplineSurface::validate`] accepts in either
    /// direction (as [`BSplineCurve::eval`]), or its control net does not hold
    /// `count_u * count_v` points.
    pub fn eval(&self, u: f64, v: f64) -> [f64; 3] {
        assert_evaluable(&self.knots_u, self.degree_u, self.count_u, "surface's u");
        assert_evaluable(&self.knots_v, self.degree_v, self.count_v, "surface's v");
        assert!(
            self.control.len() == self.count_u * self.count_v,
            "B-spline surface: {} control points for a {} x {} net",
            self.control.len(),
            self.count_u,
            self.count_v
        );
        let column = |i: usize| {
            de_boor(&self.knots_v, self.degree_v, self.count_v, v, |j| {
                self.control[j * self.count_u + i]
            })
        };
        // Only the degree_u + 1 columns of u's span matter; de Boor asks for exactly those.
        de_boor(&self.knots_u, self.degree_u, self.count_u, u, column)
    }

    /// Inserts knots in u until the u knot vector equals `target`.
    pub fn refine_u(&mut self, target: &[f64]) -> Result<()> {
        let missing = knots_to_insert(&self.knots_u, target)?;
        if missing.is_empty() {
            return Ok(());
        }
        self.validate("surface refinement")?;
        check_insertions(&self.knots_u, self.degree_u, self.count_u, &missing)?;
        let mut rows = Vec::with_capacity(self.count_v);
        for j in 0..self.count_v {
            let mut row = BSplineCurve {
                degree: self.degree_u,
                knots: self.knots_u.clone(),
                control: self.control[j * self.count_u..(j + 1) * self.count_u].to_vec(),
            };
            for &t in &missing {
                insert_into(&mut row.knots, &mut row.control, row.degree, t);
            }
            rows.push(row);
        }
        self.knots_u = rows[0].knots.clone();
        self.count_u = rows[0].control.len();
        self.control = rows.into_iter().flat_map(|r| r.control).collect();
        Ok(())
    }

    /// Inserts knots in v until the v knot vector equals `target`.
    pub fn refine_v(&mut self, target: &[f64]) -> Result<()> {
        let missing = knots_to_insert(&self.knots_v, target)?;
        if missing.is_empty() {
            return Ok(());
        }
        self.validate("surface refinement")?;
        check_insertions(&self.knots_v, self.degree_v, self.count_v, &missing)?;
        let mut columns = Vec::with_capacity(self.count_u);
        for i in 0..self.count_u {
            let mut col = BSplineCurve {
                degree: self.degree_v,
                knots: self.knots_v.clone(),
                control: (0..self.count_v)
                    .map(|j| self.control[j * self.count_u + i])
                    .collect(),
            };
            for &t in &missing {
                insert_into(&mut col.knots, &mut col.control, col.degree, t);
            }
            columns.push(col);
        }
        self.knots_v = columns[0].knots.clone();
        self.count_v = columns[0].control.len();
        let (nu, nv) = (self.count_u, self.count_v);
        self.control = (0..nv * nu)
            .map(|k| columns[k % nu].control[k / nu])
            .collect();
        Ok(())
    }

    /// The control-point-wise combination `a * self + b * other` of two surfaces with the same
    /// degrees and knot vectors.
    pub fn combine(&self, a: f64, other: &BSplineSurface, b: f64) -> Result<BSplineSurface> {
        if self.degree_u != other.degree_u
            || self.degree_v != other.degree_v
            || self.knots_u != other.knots_u
            || self.knots_v != other.knots_v
        {
            return Err(Error::invalid(
                "B-spline surface sum",
                "surfaces differ in degree or knots",
            ));
        }
        let mut out = self.clone();
        for (p, q) in out.control.iter_mut().zip(&other.control) {
            *p = add(scale(*p, a), scale(*q, b));
        }
        Ok(out)
    }
}

/// Control points of the cubic Bézier equal to the line from `a` to `b` (degree elevation
/// of a linear segment: the points at thirds).
pub(crate) fn elevate_linear(a: [f64; 3], b: [f64; 3]) -> [[f64; 3]; 4] {
    let d = sub(b, a);
    [
        a,
        add(a, scale(d, 1.0 / 3.0)),
        add(a, scale(d, 2.0 / 3.0)),
        b,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::vec3::dist;

    /// A curve built by hand without knots panics with a message naming the knot count (it
    /// used to index out of bounds), and `validate` refuses it first.
    #[test]
    #[should_panic(
        expected = "B-spline curve: 0 knots for 6 control points of degree 3; 10 needed"
    )]
    fn evaluating_a_hand_built_curve_without_knots_names_what_is_missing() {
        let mut c = curve();
        c.knots.clear();
        assert!(c.validate("curve").is_err());
        c.eval(0.5);
    }

    /// A reversed (decreasing) parameter range panics with its ends named, not inside
    /// `f64::clamp`.
    #[test]
    #[should_panic(expected = "parameter range [1, 0] is empty or not finite")]
    fn evaluating_a_curve_over_an_empty_range_names_the_range() {
        let mut c = curve();
        c.knots.reverse();
        c.eval(0.5);
    }

    /// A surface whose net is smaller than its counts say panics naming both.
    #[test]
    #[should_panic(expected = "B-spline surface: 3 control points for a 2 x 2 net")]
    fn evaluating_a_surface_with_a_short_net_names_its_size() {
        let s = BSplineSurface {
            degree_u: 1,
            degree_v: 1,
            knots_u: vec![0.0, 0.0, 1.0, 1.0],
            knots_v: vec![0.0, 0.0, 1.0, 1.0],
            count_u: 2,
            count_v: 2,
            control: vec![[0.0; 3]; 3],
        };
        s.eval(0.5, 0.5);
    }

    fn curve() -> BSplineCurve {
        BSplineCurve {
            degree: 3,
            knots: vec![0.0, 0.0, 0.0, 0.0, 0.3, 0.6, 1.0, 1.0, 1.0, 1.0],
            control: vec![
                [0.0, 0.0, 0.0],
                [1.0, 2.0, 0.0],
                [2.0, -1.0, 1.0],
                [3.0, 0.5, 0.0],
                [4.0, 1.0, 2.0],
                [5.0, 0.0, 0.0],
            ],
        }
    }

    #[test]
    fn clamped_ends_interpolate_the_end_control_points() {
        let c = curve();
        c.validate("c").unwrap();
        assert_eq!(c.eval(0.0), c.control[0]);
        assert!(dist(c.eval(1.0), c.control[5]) < 1e-15);
    }

    #[test]
    fn knot_insertion_keeps_the_shape() {
        let c = curve();
        let mut r = c.clone();
        let target = merge_knots(&c.knots, &[0.0, 0.0, 0.0, 0.0, 0.3, 0.45, 0.45, 0.9, 1.0]);
        assert_eq!(target.len(), c.knots.len() + 3);
        r.refine_to(&target).unwrap();
        assert_eq!(r.knots, target);
        assert_eq!(r.control.len(), c.control.len() + 3);
        for i in 0..=200 {
            let t = i as f64 / 200.0;
            assert!(dist(c.eval(t), r.eval(t)) < 1e-14);
        }
        assert!(
            r.refine_to(&c.knots).is_err(),
            "coarsening is not refinement"
        );
    }

    #[test]
    fn reversed_curve_runs_backwards() {
        let c = curve();
        let r = c.reversed();
        for i in 0..=50 {
            let t = i as f64 / 50.0;
            assert!(dist(c.eval(t), r.eval(1.0 - t)) < 1e-14);
        }
    }

    #[test]
    fn bad_knots_are_reported() {
        let mut c = curve();
        c.knots.pop();
        assert!(
            c.validate("member 2")
                .unwrap_err()
                .to_string()
                .contains("member 2")
        );
        let mut c = curve();
        c.knots[5] = 0.1;
        assert!(c.validate("m").is_err());
    }

    #[test]
    fn surface_refinement_keeps_the_shape() {
        let count_u = 5;
        let count_v = 4;
        let control = (0..count_u * count_v)
            .map(|k| {
                let (i, j) = ((k % count_u) as f64, (k / count_u) as f64);
                [i, j, (i * 0.7).sin() * (j * 1.3).cos()]
            })
            .collect();
        let s = BSplineSurface {
            degree_u: 3,
            degree_v: 3,
            knots_u: vec![0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.0],
            knots_v: vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0],
            count_u,
            count_v,
            control,
        };
        s.validate("s").unwrap();
        let mut r = s.clone();
        r.refine_u(&[0.0, 0.0, 0.0, 0.0, 0.2, 0.5, 0.8, 1.0, 1.0, 1.0, 1.0])
            .unwrap();
        r.refine_v(&[0.0, 0.0, 0.0, 0.0, 0.4, 0.4, 1.0, 1.0, 1.0, 1.0])
            .unwrap();
        r.validate("r").unwrap();
        assert_eq!((r.count_u, r.count_v), (7, 6));
        for k in 0..100 {
            let (u, v) = ((k % 10) as f64 / 9.0, (k / 10) as f64 / 9.0);
            assert!(dist(s.eval(u, v), r.eval(u, v)) < 1e-13);
        }
    }
}
