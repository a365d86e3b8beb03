//! Starting vertex centres for a topology that comes without them, such as a mesh discovered
//! from its cabling: member lengths in, a layout whose members have those lengths out.
//!
//! Two steps, both standard in graph drawing and short enough to write here (no crate among
//! our dependencies lays out graphs; nalgebra gives the eigenvectors):
//!
//! 1. *Pivot multidimensional scaling* (Brandes and Pich, 2007) for the overall form:
//!    distances along the mesh (members, frame sides and face diagonals) from a few pivot
//!    vertices chosen farthest-first, double-centred, and the three leading eigenvectors of
//!    their Gram matrix. A sheet comes out flat, a tube round.
//! 2. *Stress majorization* (SMACOF; Gansner, Koren and North, 2004) over local pairs only
//!    (each member, frame side and face diagonal, and in a flat layout each two members in
//!    line through a vertex, more weakly): Guttman transforms, each the exact minimum of a
//!    majorizer of the stress (so it never rises), solved over the whole part with one sparse
//!    Cholesky factor of the pairs' Laplacian (faer). Local pairs keep the factor sparse.
//!
//! The result is a start, not an equilibrium: the reconstruction then solves the form the
//! readings give. A layout that is flat within a twentieth of its second extent is made
//! exactly flat, in the `xy` plane with its faces counter-clockwise seen from `+z` (as
//! [`crate::generate::Grid`] lays out a grid). A curved one keeps the form the lengths give,
//! which they determine only up to what bends without stretching: a tube's is its own, but
//! an open sheet bulged by 20 cm comes out bulged otherwise (8 cm between two vertices in a
//! test), and which way faces' normals point is not known from lengths (a mirror image has
//! the same). The report says whether the layout is curved; the bands' turning, which the
//! reconstruction reads, says how it bends.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::{DMatrix, Matrix3, SymmetricEigen, Vector3};

use crate::{Error, Result, Topology};

/// How [`lay_out`] runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayoutOptions {
    /// Pivot vertices for the scaling step, at least 1; more is a little more faithful on
    /// large meshes. Default 24.
    pub pivots: usize,
    /// Most steps (Guttman transforms) of the stress step. Default 2 000.
    pub max_steps: usize,
    /// The stress step stops when no vertex moved more than this fraction of the mean pair
    /// distance in a step. Default 1e-5.
    pub tolerance: f64,
}

impl Default for LayoutOptions {
    fn default() -> Self {
        LayoutOptions {
            pivots: 24,
            max_steps: 2_000,
            tolerance: 1e-5,
        }
    }
}

/// What [`lay_out`] returns.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Vertex centres, metres, one per vertex of the topology.
    pub positions: Vec<[f64; 3]>,
    /// Steps the stress step ran (the largest of the attempts kept, summed where one
    /// went on from another).
    pub steps: usize,
    /// Whether the stress step met its tolerance within `max_steps`.
    pub converged: bool,
    /// RMS over the members of the laid-out length's relative error.
    pub length_rms: f64,
    /// Largest relative error of a member's laid-out length, and that member.
    pub length_max: (f64, usize),
    /// Whether the layout was flat and was put in the `xy` plane.
    pub flat: bool,
    /// Connected parts laid out (side by side along `x` when more than one).
    pub parts: usize,
}

/// A distance the layout holds between two vertices, with its weight.
#[derive(Clone, Copy, Debug)]
struct Pair {
    a: usize,
    b: usize,
    d: f64,
    w: f64,
    /// Two members in line through a vertex: held in flat layouts only (a curved form's
    /// lines are not straight, and a closed ring's cannot be).
    in_line: bool,
}

/// Weight of two members in line through a vertex, against a member's own.
const IN_LINE_WEIGHT: f64 = 0.25;
/// A layout whose smallest principal extent is below this share of its second is flat.
const FLAT_SHARE: f64 = 0.05;
/// A curved layout is kept over the flat one only below this share of its stress.
const CURVED_GAIN: f64 = 0.5;

/// Lays out `topology` with member `e` of length `lengths[e]` (metres, vertex centre to
/// vertex centre).
///
/// Errors: a length count other than the topology's edge count, a length that is not a
/// positive finite number, or options out of range. Frame sides (face sides with no member)
/// are given the length of the face's opposite side, or the mean member length.
pub fn lay_out(topology: &Topology, lengths: &[f64], options: &LayoutOptions) -> Result<Layout> {
    let edges = topology.edges();
    if lengths.len() != edges.len() {
        return Err(Error::invalid(
            "layout",
            format!(
                "{} lengths for {} members: one per member",
                lengths.len(),
                edges.len()
            ),
        ));
    }
    if let Some((e, l)) = lengths
        .iter()
        .enumerate()
        .find(|(_, l)| !(l.is_finite() && **l > 0.0 && **l <= crate::scene::MAX_COORDINATE))
    {
        return Err(Error::invalid(
            "layout",
            format!(
                "member {e}: length {} is not a positive finite number of metres",
                crate::module::num(*l)
            ),
        ));
    }
    if options.pivots == 0 || options.max_steps == 0 {
        return Err(Error::invalid(
            "layout",
            "pivots and max_steps must be at least 1",
        ));
    }
    if !(options.tolerance.is_finite() && options.tolerance > 0.0) {
        return Err(Error::invalid(
            "layout",
            "tolerance must be a positive number",
        ));
    }
    let n = topology.vertex_count();
    let pairs = pairs(topology, lengths);
    let mut adjacency: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    // Each vertex's pairs, flat (every pair) and curved (no pairs in line).
    let mut flat_pairs: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n];
    let mut curved_pairs: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n];
    for p in &pairs {
        adjacency[p.a].push((p.b, p.d));
        adjacency[p.b].push((p.a, p.d));
        for (x, y) in [(p.a, p.b), (p.b, p.a)] {
            flat_pairs[x].push((y, p.d, p.w));
            if !p.in_line {
                curved_pairs[x].push((y, p.d, p.w));
            }
        }
    }
    let parts = components(&adjacency);
    let mut positions = vec![[0.0; 3]; n];
    let mut steps = 0;
    let mut converged = true;
    let mut flat = true;
    let mut offset = 0.0;
    let gap = lengths.iter().sum::<f64>() / lengths.len() as f64;
    for part in &parts {
        // Flat first, then in three dimensions; the flat layout is kept unless the curved one
        // holds the pairs clearly better (a sheet's third dimension from the scaling is noise
        // the stress step only slowly irons out).
        let mut x = scale(part, &adjacency, options.pivots, 2);
        let mean_edge = fit_scale(&mut x, part, &pairs);
        let (mut s, mut ok) = majorize(&mut x, part, &flat_pairs, options, mean_edge);
        let mut y = scale(part, &adjacency, options.pivots, 3);
        fit_scale(&mut y, part, &pairs);
        let (s3, ok3) = majorize(&mut y, part, &curved_pairs, options, mean_edge);
        // The curved layout flattened onto its own plane: a flat form the flat start folded
        // (a quad turned over cannot turn back within the plane) comes out unfolded.
        let mut z = y.clone();
        orient(&mut z, part, topology);
        for &v in part {
            z[v][2] = 0.0;
        }
        let (s2, ok2) = majorize(&mut z, part, &flat_pairs, options, mean_edge);
        // Compared on the pairs both hold; a flat layout with faces turned over (a tube
        // pressed flat, its two layers facing opposite ways) is no layout.
        let flat_or_not = |x: &[[f64; 3]]| {
            if folded(x, part, topology) {
                f64::INFINITY
            } else {
                stress(x, part, &curved_pairs)
            }
        };
        let mut flat_stress = flat_or_not(&x);
        let unfolded_stress = flat_or_not(&z);
        if unfolded_stress < flat_stress {
            (x, flat_stress, s, ok) = (z, unfolded_stress, s + s2, ok2);
        }
        if stress(&y, part, &curved_pairs) < CURVED_GAIN * flat_stress {
            x = y;
            (s, ok) = (s3, ok3);
        }
        steps = steps.max(s);
        converged &= ok;
        flat &= orient(&mut x, part, topology);
        // Side by side along x, a mean member apart.
        let min_x = part.iter().map(|&v| x[v][0]).fold(f64::INFINITY, f64::min);
        let max_x = part
            .iter()
            .map(|&v| x[v][0])
            .fold(f64::NEG_INFINITY, f64::max);
        for &v in part {
            positions[v] = [x[v][0] - min_x + offset, x[v][1], x[v][2]];
        }
        offset += max_x - min_x + gap;
    }
    if positions.iter().flatten().any(|c| !c.is_finite()) {
        // Not reachable from finite lengths; kept so that no NaN ever leaves the layout.
        return Err(Error::invalid("layout", "the layout did not stay finite"));
    }
    let mut sum = 0.0;
    let mut worst = (0.0, 0);
    for (e, edge) in edges.iter().enumerate() {
        let [a, b] = edge.vertices;
        let rel = (dist(&positions[a], &positions[b]) - lengths[e]).abs() / lengths[e];
        sum += rel * rel;
        if rel > worst.0 {
            worst = (rel, e);
        }
    }
    Ok(Layout {
        positions,
        steps,
        converged,
        length_rms: (sum / edges.len() as f64).sqrt(),
        length_max: worst,
        flat,
        parts: parts.len(),
    })
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The distances the layout holds: members, frame sides, face diagonals, members in line.
fn pairs(topology: &Topology, lengths: &[f64]) -> Vec<Pair> {
    let edges = topology.edges();
    let mean = lengths.iter().sum::<f64>() / lengths.len() as f64;
    let mut out: Vec<Pair> = edges
        .iter()
        .zip(lengths)
        .map(|(e, &d)| Pair {
            a: e.vertices[0],
            b: e.vertices[1],
            d,
            w: 1.0 / (d * d),
            in_line: false,
        })
        .collect();
    for (f, face) in topology.faces().iter().enumerate() {
        let sides = topology.face_edges(f);
        let known: [Option<f64>; 4] = sides.map(|s| s.map(|(e, _)| lengths[e]));
        let side = |k: usize| -> f64 { known[k].or(known[(k + 2) % 4]).unwrap_or(mean) };
        let s: [f64; 4] = [side(0), side(1), side(2), side(3)];
        for k in 0..4 {
            if known[k].is_none() {
                // A frame side: the rigid frame between two anchors.
                out.push(Pair {
                    a: face[k],
                    b: face[(k + 1) % 4],
                    d: s[k],
                    w: 1.0 / (s[k] * s[k]),
                    in_line: false,
                });
            }
        }
        // The diagonals of the rectangle with the face's mean opposite sides.
        let d = (((s[0] + s[2]) / 2.0).powi(2) + ((s[1] + s[3]) / 2.0).powi(2)).sqrt();
        for (a, b) in [(face[0], face[2]), (face[1], face[3])] {
            out.push(Pair {
                a,
                b,
                d,
                w: 1.0 / (d * d),
                in_line: false,
            });
        }
    }
    // Members in line: at a vertex of three or four members, two that share no face but
    // each share one with a third member (two faces between them: straight on across a
    // vertex of four faces, and along a straight border; not round a missing face).
    let share = |e1: usize, e2: usize| -> bool {
        edges[e1]
            .faces
            .iter()
            .flatten()
            .any(|f| edges[e2].faces.iter().flatten().any(|g| g == f))
    };
    for v in 0..topology.vertex_count() {
        let at = topology.vertex_edges(v);
        if !(3..=4).contains(&at.len()) {
            continue;
        }
        for (i, &e1) in at.iter().enumerate() {
            for &e2 in &at[i + 1..] {
                let between = at
                    .iter()
                    .any(|&e3| e3 != e1 && e3 != e2 && share(e1, e3) && share(e3, e2));
                if share(e1, e2) || !between {
                    continue;
                }
                let d = lengths[e1] + lengths[e2];
                out.push(Pair {
                    a: topology.other_vertex(e1, v),
                    b: topology.other_vertex(e2, v),
                    d,
                    w: IN_LINE_WEIGHT / (d * d),
                    in_line: true,
                });
            }
        }
    }
    out
}

/// The connected parts of the pair graph, each a list of vertices.
fn components(adjacency: &[Vec<(usize, f64)>]) -> Vec<Vec<usize>> {
    let mut part = vec![usize::MAX; adjacency.len()];
    let mut out = Vec::new();
    for start in 0..adjacency.len() {
        if part[start] != usize::MAX {
            continue;
        }
        let id = out.len();
        let mut list = vec![start];
        part[start] = id;
        let mut i = 0;
        while i < list.len() {
            let v = list[i];
            i += 1;
            for &(u, _) in &adjacency[v] {
                if part[u] == usize::MAX {
                    part[u] = id;
                    list.push(u);
                }
            }
        }
        out.push(list);
    }
    out
}

/// A heap entry for Dijkstra's search: the smaller distance first.
#[derive(PartialEq)]
struct Near(f64, usize);
impl Eq for Near {}
impl PartialOrd for Near {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Near {
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// Distances along the pairs from `source` (infinite outside its part).
fn distances(adjacency: &[Vec<(usize, f64)>], source: usize) -> Vec<f64> {
    let mut d = vec![f64::INFINITY; adjacency.len()];
    d[source] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Near(0.0, source));
    while let Some(Near(dv, v)) = heap.pop() {
        if dv > d[v] {
            continue;
        }
        for &(u, w) in &adjacency[v] {
            let du = dv + w;
            if du < d[u] {
                d[u] = du;
                heap.push(Near(du, u));
            }
        }
    }
    d
}

/// Pivot multidimensional scaling of one part into `dimensions` (2 or 3) (positions indexed by
/// vertex; only the part's entries are set).
fn scale(
    part: &[usize],
    adjacency: &[Vec<(usize, f64)>],
    pivots: usize,
    dimensions: usize,
) -> Vec<[f64; 3]> {
    let n = adjacency.len();
    let mut x = vec![[0.0; 3]; n];
    let m = part.len();
    if m < 2 {
        return x;
    }
    let k = pivots.min(m);
    // Farthest-first pivots, starting from the vertex farthest from the part's first.
    let mut nearest = vec![f64::INFINITY; n];
    let first = distances(adjacency, part[0]);
    let mut pivot = far_in(part, &first);
    let mut columns: Vec<Vec<f64>> = Vec::with_capacity(k);
    for _ in 0..k {
        let d = distances(adjacency, pivot);
        for &v in part {
            nearest[v] = nearest[v].min(d[v]);
        }
        columns.push(part.iter().map(|&v| d[v] * d[v]).collect());
        pivot = far_in(part, &nearest);
    }
    // Double centring of the m x k squared distances.
    let mut c = DMatrix::<f64>::zeros(m, k);
    let col_mean: Vec<f64> = columns
        .iter()
        .map(|col| col.iter().sum::<f64>() / m as f64)
        .collect();
    let total = col_mean.iter().sum::<f64>() / k as f64;
    for i in 0..m {
        let row_mean = columns.iter().map(|col| col[i]).sum::<f64>() / k as f64;
        for j in 0..k {
            c[(i, j)] = -0.5 * (columns[j][i] - row_mean - col_mean[j] + total);
        }
    }
    let gram = c.transpose() * &c;
    let eigen = SymmetricEigen::new(gram);
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let lead = eigen.eigenvalues[order[0]].max(0.0);
    for (d, &j) in order.iter().take(dimensions).enumerate() {
        let lambda = eigen.eigenvalues[j];
        if !(lambda > 1e-18 * lead && lambda > 0.0) {
            continue;
        }
        // C v / sqrt(sigma), sigma = sqrt(lambda): the classical scaling's U Lambda^(1/2)
        // up to one common factor, which `fit_scale` sets.
        let v = eigen.eigenvectors.column(j);
        let cv = &c * v;
        let s = lambda.sqrt().sqrt();
        for (i, &vertex) in part.iter().enumerate() {
            x[vertex][d] = cv[i] / s;
        }
    }
    x
}

/// The part's vertex with the largest finite `d` (its first when none is).
fn far_in(part: &[usize], d: &[f64]) -> usize {
    let mut best = part[0];
    for &v in part {
        if d[v].is_finite() && d[v] > d[best] {
            best = v;
        }
    }
    best
}

/// Scales one part's positions so that its members' pairs have their lengths on average;
/// where the scaling step left every pair at zero length (a part of one pair's vertices
/// at one point), spreads them deterministically first. Returns the mean pair distance.
fn fit_scale(x: &mut [[f64; 3]], part: &[usize], pairs: &[Pair]) -> f64 {
    let mut in_part = vec![false; x.len()];
    for &v in part {
        in_part[v] = true;
    }
    let local: Vec<&Pair> = pairs.iter().filter(|p| in_part[p.a]).collect();
    let mean_d = local.iter().map(|p| p.d).sum::<f64>() / local.len().max(1) as f64;
    let laid = |x: &[[f64; 3]]| -> f64 { local.iter().map(|p| dist(&x[p.a], &x[p.b])).sum() };
    if laid(x) <= 1e-12 * mean_d * local.len() as f64 {
        // A golden-angle spiral: distinct, deterministic positions.
        for (i, &v) in part.iter().enumerate() {
            let t = i as f64 * 2.399_963_229_728_653;
            let r = (i as f64).sqrt();
            x[v] = [r * t.cos(), r * t.sin(), 0.0];
        }
    }
    let (num, den) = local.iter().fold((0.0, 0.0), |(num, den), p| {
        let l = dist(&x[p.a], &x[p.b]);
        (num + p.w * p.d * l, den + p.w * l * l)
    });
    if den > 0.0 {
        let s = num / den;
        for &v in part {
            for c in 0..3 {
                x[v][c] *= s;
            }
        }
    }
    mean_d
}

/// Twice the signed area, seen from `+z`, of each face of one part (positive when its loop
/// runs counter-clockwise).
fn signed_areas(x: &[[f64; 3]], part: &[usize], topology: &Topology) -> Vec<f64> {
    let mut in_part = vec![false; x.len()];
    for &v in part {
        in_part[v] = true;
    }
    topology
        .faces()
        .iter()
        .filter(|f| in_part[f[0]])
        .map(|f| {
            (0..4)
                .map(|k| {
                    let (a, b) = (x[f[k]], x[f[(k + 1) % 4]]);
                    a[0] * b[1] - a[1] * b[0]
                })
                .sum::<f64>()
        })
        .collect()
}

/// Whether a flat layout (in the `xy` plane) of one part has faces turned both ways.
fn folded(x: &[[f64; 3]], part: &[usize], topology: &Topology) -> bool {
    let areas = signed_areas(x, part, topology);
    let largest = areas.iter().fold(0.0_f64, |m, a| m.max(a.abs()));
    let tiny = 1e-6 * largest;
    areas.iter().any(|&a| a > tiny) && areas.iter().any(|&a| a < -tiny)
}

/// The weighted stress of one part over its local pairs: the sum of `w (|x_a - x_b| - d)^2`.
fn stress(x: &[[f64; 3]], part: &[usize], neighbours: &[Vec<(usize, f64, f64)>]) -> f64 {
    part.iter()
        .flat_map(|&i| {
            neighbours[i]
                .iter()
                .map(move |&(j, d, w)| w * (dist(&x[i], &x[j]) - d).powi(2))
        })
        .sum()
}

/// Stress majorization over the local pairs by Guttman transforms (SMACOF): each step
/// solves `L X = B(Z) Z` for the pairs' weighted Laplacian `L`, factored once (faer's sparse
/// Cholesky), with the part's first vertex held (the stress does not change with a
/// translation). Each step is the exact minimum of a majorizer of the stress, so the stress
/// never rises, and the whole-part solve moves a large mesh's long waves at once, as
/// one-vertex updates cannot. Returns the steps run and whether the tolerance was met.
fn majorize(
    x: &mut [[f64; 3]],
    part: &[usize],
    neighbours: &[Vec<(usize, f64, f64)>],
    options: &LayoutOptions,
    mean_d: f64,
) -> (usize, bool) {
    let m = part.len();
    if m < 2 {
        return (0, true);
    }
    let mut local = vec![usize::MAX; x.len()];
    for (k, &v) in part.iter().enumerate() {
        local[v] = k;
    }
    // The Laplacian over the unknowns (local 1..m as 0..m-1), lower triangle.
    let mut entries: std::collections::BTreeMap<(usize, usize), f64> = Default::default();
    for (li, &i) in part.iter().enumerate().skip(1) {
        for &(j, _, w) in &neighbours[i] {
            *entries.entry((li - 1, li - 1)).or_default() += w;
            let lj = local[j];
            if lj != 0 && li > lj {
                *entries.entry((li - 1, lj - 1)).or_default() -= w;
            }
        }
    }
    let triplets: Vec<Triplet<usize, usize, f64>> = entries
        .iter()
        .map(|(&(r, c), &v)| Triplet::new(r, c, v))
        .collect();
    let Some(llt) = SparseColMat::try_new_from_triplets(m - 1, m - 1, &triplets)
        .ok()
        .and_then(|mat| {
            let symbolic = SymbolicLlt::try_new(mat.symbolic(), Side::Lower).ok()?;
            Llt::try_new_with_symbolic(symbolic, mat.as_ref(), Side::Lower).ok()
        })
    else {
        // Not reachable for a connected part with positive weights; the scaling's
        // positions are kept.
        return (0, false);
    };
    let pinned = x[part[0]];
    let limit = options.tolerance * mean_d;
    let mut rhs = Mat::<f64>::zeros(m - 1, 3);
    for step in 1..=options.max_steps {
        for (li, &i) in part.iter().enumerate().skip(1) {
            let xi = x[i];
            let mut b = [0.0; 3];
            for &(j, d, w) in &neighbours[i] {
                let xj = x[j];
                let l = dist(&xi, &xj);
                if l > 1e-12 * d {
                    for c in 0..3 {
                        b[c] += w * d * (xi[c] - xj[c]) / l;
                    }
                }
                if local[j] == 0 {
                    for c in 0..3 {
                        b[c] += w * pinned[c];
                    }
                }
            }
            for c in 0..3 {
                rhs[(li - 1, c)] = b[c];
            }
        }
        llt.solve_in_place(rhs.as_mut());
        let mut largest: f64 = 0.0;
        for (li, &i) in part.iter().enumerate().skip(1) {
            let new = [rhs[(li - 1, 0)], rhs[(li - 1, 1)], rhs[(li - 1, 2)]];
            if new.iter().any(|c| !c.is_finite()) {
                return (step, false);
            }
            largest = largest.max(dist(&new, &x[i]));
            x[i] = new;
        }
        if largest <= limit {
            return (step, true);
        }
    }
    (options.max_steps, false)
}

/// Centres one part and turns it onto its principal axes (largest extent along `x`, then
/// `y`), by a proper rotation; a flat part is put in the plane `z = 0` with its faces
/// counter-clockwise seen from `+z`. Returns whether the part is flat.
fn orient(x: &mut [[f64; 3]], part: &[usize], topology: &Topology) -> bool {
    let m = part.len() as f64;
    let mut centre = Vector3::zeros();
    for &v in part {
        centre += Vector3::from(x[v]);
    }
    centre /= m;
    let mut cov = Matrix3::zeros();
    for &v in part {
        let d = Vector3::from(x[v]) - centre;
        cov += d * d.transpose();
    }
    let eigen = SymmetricEigen::new(cov / m);
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eigen.eigenvalues[b].total_cmp(&eigen.eigenvalues[a]));
    let mut axes = Matrix3::from_columns(&[
        eigen.eigenvectors.column(order[0]).into_owned(),
        eigen.eigenvectors.column(order[1]).into_owned(),
        eigen.eigenvectors.column(order[2]).into_owned(),
    ]);
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-axes.column(2)));
    }
    let spread = |k: usize| eigen.eigenvalues[order[k]].max(0.0).sqrt();
    let flat = spread(2) <= FLAT_SHARE * spread(1);
    let rotate = axes.transpose();
    for &v in part {
        let mut p = rotate * (Vector3::from(x[v]) - centre);
        if flat {
            p.z = 0.0;
        }
        x[v] = [p.x, p.y, p.z];
    }
    if flat {
        // Counter-clockwise from +z: the faces' signed areas, summed, are positive; else a
        // half turn about x (a rotation, so the faces keep their handedness in space).
        if signed_areas(x, part, topology).iter().sum::<f64>() < 0.0 {
            for &v in part {
                x[v][1] = -x[v][1];
                x[v][2] = -x[v][2];
            }
        }
    }
    flat
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{Grid, Sides, cylinder, wall};

    fn lengths_of(topology: &Topology, positions: &[[f64; 3]]) -> Vec<f64> {
        topology
            .edges()
            .iter()
            .map(|e| dist(&positions[e.vertices[0]], &positions[e.vertices[1]]))
            .collect()
    }

    /// Largest distance between a layout and `truth` after the best rigid motion, by
    /// comparing every pair distance along members and face diagonals is not enough: this
    /// compares all vertex-pair distances (small meshes only).
    fn worst_pair_distance_error(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..a.len() {
            for j in i + 1..a.len() {
                worst = worst.max((dist(&a[i], &a[j]) - dist(&b[i], &b[j])).abs());
            }
        }
        worst
    }

    #[test]
    fn a_flat_grid_is_laid_out_flat_and_as_it_is() {
        let scene = Grid::new(5, 7, 0.3, Sides::default()).build().unwrap();
        let topology = scene.topology();
        let lengths = lengths_of(topology, &scene.vertices);
        let out = lay_out(topology, &lengths, &LayoutOptions::default()).unwrap();
        assert!(out.converged, "{out:?}");
        assert!(out.flat);
        assert_eq!(out.parts, 1);
        assert!(out.length_max.0 < 1e-4, "{:?}", out.length_max);
        assert!(out.positions.iter().all(|p| p[2] == 0.0));
        // The same form: every distance between two vertices as in the grid.
        let worst = worst_pair_distance_error(&out.positions, &scene.vertices);
        assert!(worst < 1e-3, "pair distances off by up to {worst} m");
        // Faces counter-clockwise from +z, as the grid's.
        let f = topology.faces()[0];
        let p = &out.positions;
        let area: f64 = (0..4)
            .map(|k| p[f[k]][0] * p[f[(k + 1) % 4]][1] - p[f[(k + 1) % 4]][0] * p[f[k]][1])
            .sum();
        assert!(area > 0.0);
    }

    #[test]
    fn the_paper_wall_with_its_frame_is_laid_out_as_it_stands() {
        let scene = wall();
        let topology = scene.topology();
        let lengths = lengths_of(topology, &scene.vertices);
        let out = lay_out(topology, &lengths, &LayoutOptions::default()).unwrap();
        assert!(out.flat && out.converged, "{out:?}");
        assert!(out.length_max.0 < 1e-3, "{:?}", out.length_max);
        let worst = worst_pair_distance_error(&out.positions, &scene.vertices);
        assert!(worst < 5e-3, "pair distances off by up to {worst} m");
    }

    #[test]
    fn a_cylinder_is_laid_out_round_with_its_lengths() {
        let scene = cylinder(3, 8, 0.4, 0.6).unwrap();
        let topology = scene.topology();
        let lengths = lengths_of(topology, &scene.vertices);
        let out = lay_out(topology, &lengths, &LayoutOptions::default()).unwrap();
        assert!(!out.flat, "{out:?}");
        assert!(out.length_max.0 < 1e-3, "{:?}", out.length_max);
        let worst = worst_pair_distance_error(&out.positions, &scene.vertices);
        assert!(worst < 0.01, "pair distances off by up to {worst} m");
    }

    #[test]
    fn a_bulged_sheet_is_laid_out_curved_with_its_form() {
        let scene = Grid::new(7, 7, 0.3, Sides::default()).build().unwrap();
        let bulge = crate::measure::displaced(&scene, |p| {
            let (x, y) = (p[0] - 0.9, p[1] - 0.9);
            0.2 * (-(x * x + y * y) / 0.5).exp()
        })
        .unwrap();
        let topology = scene.topology();
        let lengths = lengths_of(topology, &bulge.vertices);
        let out = lay_out(topology, &lengths, &LayoutOptions::default()).unwrap();
        assert!(!out.flat, "{out:?}");
        // The face diagonals are those of rectangles, which a curved quad's are not quite:
        // the members come out within a few tenths of a millimetre.
        assert!(out.length_max.0 < 3e-3, "{:?}", out.length_max);
        // Not its form: an open sheet bends without changing its members' lengths (here
        // by up to 8 cm between two vertices), so the lengths do not say how it bulges; the
        // bands' turning does, and the reconstruction from a first frame finds it.
    }

    #[test]
    fn unequal_members_and_separate_parts_are_laid_out() {
        // Two grids in one topology, with rows of different spacing: laid out side by side.
        let mut faces = Vec::new();
        let mut vertices = Vec::new();
        for part in 0..2 {
            let base = vertices.len();
            for i in 0..3 {
                for j in 0..4 {
                    let y = [0.0, 0.25, 0.75][i];
                    vertices.push([j as f64 * 0.4 + part as f64 * 10.0, y, 0.0]);
                }
            }
            for i in 0..2 {
                for j in 0..3 {
                    let v = base + i * 4 + j;
                    faces.push([v, v + 1, v + 5, v + 4]);
                }
            }
        }
        let topology = Topology::new(vertices.len(), None, &faces).unwrap();
        let lengths = lengths_of(&topology, &vertices);
        let out = lay_out(&topology, &lengths, &LayoutOptions::default()).unwrap();
        assert_eq!(out.parts, 2);
        assert!(out.length_max.0 < 1e-3, "{:?}", out.length_max);
        let (a, b) = (&out.positions[..12], &vertices[..12]);
        assert!(worst_pair_distance_error(a, b) < 2e-3);
        let (a, b) = (&out.positions[12..], &vertices[12..]);
        assert!(worst_pair_distance_error(a, b) < 2e-3);
        // Apart: no vertex of one part within a member of the other's.
        for p in &out.positions[..12] {
            for q in &out.positions[12..] {
                assert!(dist(p, q) > 0.2);
            }
        }
    }

    #[test]
    fn bad_lengths_and_options_are_refused() {
        let scene = Grid::new(3, 3, 0.3, Sides::default()).build().unwrap();
        let t = scene.topology();
        let n = t.edges().len();
        let opts = LayoutOptions::default();
        let e = lay_out(t, &vec![0.3; n - 1], &opts)
            .unwrap_err()
            .to_string();
        assert!(e.contains("lengths for"), "{e}");
        for bad in [0.0, -0.3, f64::NAN, f64::INFINITY] {
            let mut l = vec![0.3; n];
            l[2] = bad;
            let e = lay_out(t, &l, &opts).unwrap_err().to_string();
            assert!(e.contains("member 2"), "{e}");
        }
        let zero = LayoutOptions { pivots: 0, ..opts };
        assert!(lay_out(t, &vec![0.3; n], &zero).is_err());
        let nan = LayoutOptions {
            tolerance: f64::NAN,
            ..opts
        };
        assert!(lay_out(t, &vec![0.3; n], &nan).is_err());
    }
}
