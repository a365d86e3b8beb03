//! Geometry to band readings: what each module's bands read when the mesh has a given shape.
//!
//! The inverse of sensing in the reconstruction model: for each member polyline laid out as
//! the scene's T-Module (same point count), the free spans' arc lengths and in-plane turning
//! angles give the band extensions. Used to produce the target lengths of a designed shape,
//! and to test that a reconstruction reproduces the shape its readings came from.
//!
//! [`measure`], what the `meshtwin measure` command runs, checks the geometry against the
//! scene and its readings against what a frame may hold, so that it only writes frames that
//! [`crate::reconstruct`] reads. The library's own solves measure shapes the modules may not
//! reach (the inverse solve's fits, clamped afterwards; the softest motion's moved answers)
//! through `measure_unchecked`, which checks only the counts.

use nalgebra::Vector3;

use crate::error::{Error, Result};
use crate::frame::{Frame, reading_problem};
use crate::geometry::Geometry;
use crate::module::SegmentKind;
use crate::scene::{Scene, Sensors};
use crate::sensing::Reading;

type V3 = Vector3<f64>;

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// Spans (arc lengths) and turning angles of one member polyline, laid out as `kinds`.
fn member_state(points: &[[f64; 3]], kinds: &[SegmentKind], m: V3) -> ([f64; 2], [f64; 2]) {
    let mut spans = [0.0; 2];
    let mut turning = [0.0; 2];
    let side = |k: SegmentKind| match k {
        SegmentKind::SpanA => Some(0),
        SegmentKind::SpanB => Some(1),
        _ => None,
    };
    for (j, &k) in kinds.iter().enumerate() {
        if let Some(s) = side(k) {
            spans[s] += (v3(points[j + 1]) - v3(points[j])).norm();
        }
    }
    // A span turns by every joint it touches: the joints inside it and the two where the
    // rigid parts (cylinder, guide) clamp it, so its turning is the relative rotation of its
    // clamps, as `MemberLayout::joint_angles` lays a sensed turning out.
    for j in 1..kinds.len() {
        let e1 = v3(points[j]) - v3(points[j - 1]);
        let e2 = v3(points[j + 1]) - v3(points[j]);
        let angle = m.dot(&e1.cross(&e2)).atan2(e1.dot(&e2));
        if let Some(s) = side(kinds[j - 1]).or(side(kinds[j])) {
            turning[s] += angle;
        }
    }
    (spans, turning)
}

/// The frame of readings a scene's modules give for `geometry`: band extensions (outer and,
/// when the scene senses them, inner) on each side.
///
/// The geometry is checked against the scene first ([`Geometry::check`]: counts, finite
/// coordinates within 10 km, the T-Module's point count, each member starting and ending at
/// its vertex centres within [`crate::geometry::MEMBER_END_TOLERANCE`]), and every reading it
/// gives against the range a frame may hold (the check [`Frame::check`] makes, shared: a
/// free span of zero or less, an extension below `-travel` or above twice the travel), so
/// that the frame returned is one that [`crate::reconstruct`] reads. A shape the modules
/// cannot reach is an error naming the member, its spans and the module's range; readings
/// merely outside the module's travel pass, as in a frame.
pub fn measure(scene: &Scene, geometry: &Geometry) -> Result<Frame> {
    geometry.check(scene)?;
    let p = &scene.module;
    let (frame, spans) = measure_spans(scene, geometry)?;
    for (e, (r, s)) in frame.edges.iter().zip(spans).enumerate() {
        let Some(r) = r else { continue };
        let problem = match s.iter().position(|&s| s <= 0.0) {
            Some(k) => {
                let (first, last) = span_points(scene, k);
                Some(format!(
                    "its side-{} free span is {} m long (its points {first} to {last} coincide)",
                    ["a", "b"][k],
                    s[k],
                ))
            }
            None => reading_problem(r, scene)
                .map(|m| format!("it measures to readings no frame may hold: {m}")),
        };
        if let Some(problem) = problem {
            return Err(Error::invalid(
                format!("geometry member {e}"),
                format!(
                    "{problem}; its free spans are {:.4} m and {:.4} m, the module's {:.4} to {:.4} m",
                    s[0],
                    s[1],
                    p.span_min(),
                    p.span_min() + p.travel()
                ),
            ));
        }
    }
    Ok(frame)
}

/// The first and last polyline points of side `k`'s free span in the scene's layout.
fn span_points(scene: &Scene, k: usize) -> (usize, usize) {
    let p = &scene.module;
    let layout = p.layout(p.span_min(), p.span_min());
    let kind = [SegmentKind::SpanA, SegmentKind::SpanB][k];
    let first = layout
        .segments
        .iter()
        .position(|s| s.0 == kind)
        .unwrap_or(0);
    let last = layout
        .segments
        .iter()
        .rposition(|s| s.0 == kind)
        .unwrap_or(0);
    (first, last + 1)
}

/// [`measure`] without its checks: the readings of any shape with the scene's counts and
/// point counts (refused otherwise), even one the modules cannot reach (extensions beyond
/// what a frame may hold, spans of zero, members away from their vertices). For the library's
/// own solves, which measure shapes on their way (the inverse solve's fits and predictions,
/// clamped afterwards; the softest motion's moved answers).
pub(crate) fn measure_unchecked(scene: &Scene, geometry: &Geometry) -> Result<Frame> {
    measure_spans(scene, geometry).map(|(frame, _)| frame)
}

/// The readings and each member's free spans (arc lengths of sides a and b).
fn measure_spans(scene: &Scene, geometry: &Geometry) -> Result<(Frame, Vec<[f64; 2]>)> {
    geometry.check_layout(scene)?;
    let topo = scene.topology();
    let p = &scene.module;
    let layout = p.layout(p.span_min(), p.span_min());
    let kinds: Vec<SegmentKind> = layout.segments.iter().map(|s| s.0).collect();
    let normals: Vec<Option<[f64; 3]>> = (0..geometry.vertices.len())
        .map(|v| topo.vertex_normal(v, &geometry.vertices))
        .collect();
    let inner = scene.sensors == Sensors::OuterInner;
    let mut edges = Vec::with_capacity(scene.edge_count());
    let mut all_spans = Vec::with_capacity(scene.edge_count());
    for (e, edge) in topo.edges().iter().enumerate() {
        let points = &geometry.members[e];
        let [a, b] = edge.vertices;
        let chord = v3(points[points.len() - 1]) - v3(points[0]);
        let n = normals[a].map(v3).unwrap_or_default() + normals[b].map(v3).unwrap_or_default();
        let mut m = n.cross(&chord);
        if m.norm() < 1e-12 {
            // No vertex normals: the plane of the member's largest offset from its chord.
            let t = chord.normalize();
            let off = points
                .iter()
                .map(|q| {
                    let d = v3(*q) - v3(points[0]);
                    d - t * d.dot(&t)
                })
                .fold(
                    V3::zeros(),
                    |best, d| if d.norm() > best.norm() { d } else { best },
                );
            m = off.cross(&t);
        }
        let m = if m.norm() > 0.0 {
            m.normalize()
        } else {
            V3::z()
        };
        let (spans, turning) = member_state(points, &kinds, m);
        edges.push(Some(Reading::from_state(p, spans, turning, inner)));
        all_spans.push(spans);
    }
    Ok((Frame::new(0.0, edges), all_spans))
}

/// A geometry made by displacing the scene's start geometry along its vertex normals by
/// `offset(point)` metres: vertices move along their own normals, member points (laid out
/// along each straight start chord as the T-Module lays them out) along the normal
/// interpolated between the two ends. With [`measure`], it turns a designed surface into the
/// readings a mesh lying on it would give (not an equilibrium of the reconstruction model).
/// Refuses a point whose coordinate is not finite or beyond [`crate::scene::MAX_COORDINATE`].
pub fn displaced(scene: &Scene, offset: impl Fn([f64; 3]) -> f64) -> Result<Geometry> {
    scene.validate()?;
    let topo = scene.topology();
    let p = &scene.module;
    let normals: Vec<V3> = (0..scene.vertices.len())
        .map(|v| {
            topo.vertex_normal(v, &scene.vertices)
                .map(v3)
                .unwrap_or_default()
        })
        .collect();
    let lift = |x: V3, n: V3| -> [f64; 3] {
        let q = x + n * offset([x.x, x.y, x.z]);
        [q.x, q.y, q.z]
    };
    let vertices = (0..scene.vertices.len())
        .map(|v| lift(v3(scene.vertices[v]), normals[v]))
        .collect();
    let mut members = Vec::with_capacity(scene.edge_count());
    for (e, edge) in topo.edges().iter().enumerate() {
        let [a, b] = edge.vertices;
        let (xa, xb) = (v3(scene.vertices[a]), v3(scene.vertices[b]));
        let chord = (xb - xa).norm();
        if chord <= p.fixed_length() {
            return Err(Error::invalid(
                format!("scene edge {e}"),
                format!("its start length {chord} m is not longer than the module's rigid parts"),
            ));
        }
        let span = (chord - p.fixed_length()) / 2.0;
        let layout = p.layout(span, span);
        let mut t = 0.0;
        let mut pts = vec![lift(xa, normals[a])];
        for s in &layout.segments {
            t += s.1 / chord;
            let n = normals[a] * (1.0 - t) + normals[b] * t;
            pts.push(lift(xa + (xb - xa) * t, n));
        }
        members.push(pts);
    }
    let shape = Geometry::of_shape(vertices, members);
    // An offset that is not finite, or that throws a point beyond the scenes' bound, names
    // the point rather than returning it.
    shape.check_coordinates()?;
    Ok(shape)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{Grid, Sides};
    use crate::module::ModuleParams;

    fn grid(rows: usize, cols: usize) -> Scene {
        Grid::new(rows, cols, 0.3, Sides::WALL).build().unwrap()
    }

    fn refused(scene: &Scene, g: &Geometry) -> String {
        measure(scene, g).unwrap_err().to_string()
    }

    /// A shape of the scene measures, and the frame it gives is one a frame reader accepts.
    #[test]
    fn a_shape_of_the_scene_measures_to_a_readable_frame() {
        let s = grid(3, 3);
        let g = displaced(&s, |[x, y, _]| 0.05 * (x * 3.0).sin() * (y * 3.0).sin()).unwrap();
        let f = measure(&s, &g).unwrap();
        f.check(&s).unwrap();
        assert_eq!(f, measure_unchecked(&s, &g).unwrap());
    }

    /// Members far longer than a T-Module reaches: refused naming the member and its spans,
    /// with the frame reader's own message for the readings the unchecked path gives.
    #[test]
    fn members_beyond_the_module_are_refused_as_the_frame_reader_would() {
        let s = grid(3, 3);
        let mut g = displaced(&s, |_| 0.0).unwrap();
        let scale = |q: &mut [f64; 3]| *q = q.map(|c| 8.0 * c);
        g.vertices.iter_mut().for_each(scale);
        g.members.iter_mut().flatten().for_each(scale);
        let err = refused(&s, &g);
        assert!(
            err.starts_with("geometry member 0: it measures to readings no frame may hold: outer band extension 0.53"),
            "{err}"
        );
        assert!(
            err.contains(
                "its free spans are 0.5600 m and 0.5600 m, the module's 0.0300 to 0.2000 m"
            ),
            "{err}"
        );
        // The same check as the frame reader's: the unchecked readings are refused there with
        // the same words.
        let frame = measure_unchecked(&s, &g).unwrap();
        let read = frame.check(&s).unwrap_err().to_string();
        let words = read.strip_prefix("frame edge 0: ").unwrap();
        assert!(err.contains(words), "{err}\n{read}");
        // Merely beyond the module's travel (extensions of 0.25 m): measured, as a frame
        // holding them passes its reader.
        let mut g = displaced(&s, |_| 0.0).unwrap();
        let four = |q: &mut [f64; 3]| *q = q.map(|c| 4.0 * c);
        g.vertices.iter_mut().for_each(four);
        g.members.iter_mut().flatten().for_each(four);
        measure(&s, &g).unwrap().check(&s).unwrap();
    }

    /// Every point at the origin: zero spans, refused.
    #[test]
    fn a_collapsed_geometry_is_refused() {
        let s = grid(3, 3);
        let mut g = displaced(&s, |_| 0.0).unwrap();
        g.vertices.iter_mut().for_each(|q| *q = [0.0; 3]);
        g.members.iter_mut().flatten().for_each(|q| *q = [0.0; 3]);
        let err = refused(&s, &g);
        assert!(
            err.starts_with(
                "geometry member 0: its side-a free span is 0 m long (its points 1 to 2 coincide)"
            ),
            "{err}"
        );
    }

    /// Vertices far away, or off their members' ends; a geometry of another scene with the
    /// same counts.
    #[test]
    fn vertices_are_checked_against_the_members_and_the_scene() {
        let s = grid(3, 3);
        let flat = displaced(&s, |_| 0.0).unwrap();
        let mut g = flat.clone();
        g.vertices[0] = [1e200, 0.0, 0.0];
        let err = refused(&s, &g);
        assert!(
            err.contains(
                "geometry vertex 0: coordinate 1e200 is not a finite number within 10000 m"
            ),
            "{err}"
        );
        let mut g = flat.clone();
        g.members[3][2] = [0.0, 0.0, 2e4];
        assert!(refused(&s, &g).contains("geometry member 3 point 2: coordinate 20000"));
        // Vertex 4 (the centre) moved 5 cm up, its members left where they were: edge 3
        // (vertices 1-4) is the first member that ends there.
        let mut g = flat.clone();
        g.vertices[4][2] += 0.05;
        let err = refused(&s, &g);
        assert!(
            err.starts_with("geometry member 3: its last point [0.3, 0.3")
                && err.contains("is 0.0500 m from the centre of vertex 4 [0.3, 0.3, 0.05], the edge's second vertex"),
            "{err}"
        );
        // Within the tolerance (a document rounded to 0.1 mm): measured.
        let mut g = flat.clone();
        g.vertices[4][2] += 0.9 * crate::geometry::MEMBER_END_TOLERANCE;
        measure(&s, &g).unwrap();
        // A 3 x 2 grid has a 2 x 3 grid's counts (6 vertices, 7 edges), not its edges.
        let (a, b) = (grid(2, 3), grid(3, 2));
        assert_eq!(
            (a.vertices.len(), a.edge_count()),
            (b.vertices.len(), b.edge_count())
        );
        let err = refused(&a, &displaced(&b, |_| 0.0).unwrap());
        assert!(err.contains("from the centre of vertex"), "{err}");
        // Counts and point counts.
        let mut g = flat.clone();
        g.vertices.pop();
        assert!(refused(&s, &g).contains("has 8 vertices and 12 members"));
        let mut g = flat;
        g.members[5].pop();
        assert!(refused(&s, &g).contains("geometry member 5: has 5 points"));
    }

    /// A member laid out with the turning angles sensing gives reads those angles back, for
    /// the paper's six-point polyline and for refined spans.
    #[test]
    fn measured_turning_is_the_laid_out_turning() {
        for segments in [1, 3] {
            let p = ModuleParams {
                segments,
                ..Default::default()
            };
            let layout = p.layout(0.1, 0.14);
            let (ta, tb) = (0.3, -0.2);
            let pts: Vec<[f64; 3]> = layout
                .planar_points(&layout.joint_angles(ta, tb))
                .iter()
                .map(|q| [q[0], q[1], 0.0])
                .collect();
            let kinds: Vec<SegmentKind> = layout.segments.iter().map(|s| s.0).collect();
            // The bending-plane normal for a bulge toward +y along +x: m = y x x = -z.
            let (spans, turning) = member_state(&pts, &kinds, V3::new(0.0, 0.0, -1.0));
            assert!((turning[0] - ta).abs() < 1e-12, "{segments}: {turning:?}");
            assert!((turning[1] - tb).abs() < 1e-12, "{segments}: {turning:?}");
            assert!((spans[0] - 0.1).abs() < 1e-12 && (spans[1] - 0.14).abs() < 1e-12);
        }
    }
}
