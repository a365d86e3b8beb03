//! Geometry to band readings: what each module's bands read when the mesh has a given shape.
//!
//! The inverse of sensing in the reconstruction model: for each member polyline laid out as
//! the scene's T-Module (same point count), the free spans' arc lengths and in-plane turning
//! angles give the band extensions. Used to produce the target lengths of a designed shape,
//! and to test that a reconstruction reproduces the shape its readings came from.

use nalgebra::Vector3;

use crate::error::{Error, Result};
use crate::frame::Frame;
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
/// when the scene senses them, inner) on each side. Member polylines must have the point
/// count of the scene's module layout.
pub fn measure(scene: &Scene, geometry: &Geometry) -> Result<Frame> {
    let topo = scene.topology();
    if geometry.vertices.len() != scene.vertices.len()
        || geometry.members.len() != scene.edge_count()
    {
        return Err(Error::invalid(
            "geometry",
            format!(
                "has {} vertices and {} members; the scene has {} and {}",
                geometry.vertices.len(),
                geometry.members.len(),
                scene.vertices.len(),
                scene.edge_count()
            ),
        ));
    }
    let p = &scene.module;
    let layout = p.layout(p.span_min(), p.span_min());
    let kinds: Vec<SegmentKind> = layout.segments.iter().map(|s| s.0).collect();
    let normals: Vec<Option<[f64; 3]>> = (0..geometry.vertices.len())
        .map(|v| topo.vertex_normal(v, &geometry.vertices))
        .collect();
    let inner = scene.sensors == Sensors::OuterInner;
    let mut edges = Vec::with_capacity(scene.edge_count());
    for (e, edge) in topo.edges().iter().enumerate() {
        let points = &geometry.members[e];
        if points.len() != layout.point_count() {
            return Err(Error::invalid(
                format!("geometry member {e}"),
                format!(
                    "has {} points; the scene's T-Module layout has {}",
                    points.len(),
                    layout.point_count()
                ),
            ));
        }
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
    }
    Ok(Frame::new(0.0, edges))
}

/// A geometry made by displacing the scene's start geometry along its vertex normals by
/// `offset(point)` metres: vertices move along their own normals, member points (laid out
/// along each straight start chord as the T-Module lays them out) along the normal
/// interpolated between the two ends. With [`measure`], it turns a designed surface into the
/// readings a mesh lying on it would give (not an equilibrium of the reconstruction model).
pub fn displaced(scene: &Scene, offset: impl Fn([f64; 3]) -> f64) -> Result<Geometry> {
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
    Ok(Geometry::of_shape(vertices, members))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::module::ModuleParams;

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
