//! The figures that compare two studios' geometries and summarise latencies.

use meshtwin::inverse::{Bvh, target_from_geometry};
use meshtwin::{Geometry, Scene};
use serde::Serialize;

/// Root mean square distance between corresponding member polyline points (vertex centres
/// included, as each polyline starts and ends at one) of two geometries of the same scene, in
/// metres; `None` when their layouts differ.
pub fn rms_distance(a: &Geometry, b: &Geometry) -> Option<f64> {
    if a.members.len() != b.members.len() {
        return None;
    }
    let (mut sum, mut n) = (0.0, 0usize);
    for (ma, mb) in a.members.iter().zip(&b.members) {
        if ma.len() != mb.len() {
            return None;
        }
        for (p, q) in ma.iter().zip(mb) {
            sum += (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>();
            n += 1;
        }
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// Root mean square distance between corresponding vertex centres of two geometries of the
/// same scene, in metres; `None` when their vertex counts differ or there is none.
pub fn rms_vertex_distance(a: &Geometry, b: &Geometry) -> Option<f64> {
    if a.vertices.len() != b.vertices.len() || a.vertices.is_empty() {
        return None;
    }
    let sum: f64 = a
        .vertices
        .iter()
        .zip(&b.vertices)
        .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>())
        .sum();
    Some((sum / a.vertices.len() as f64).sqrt())
}

/// Root mean square distance from every member polyline point of `a` to the surface of
/// `b`, a geometry of `b_scene` (its Coons patches, 6 samples a face side), in metres: the
/// comparison of two meshes of different topology or size. `None` when `b` has no surface.
pub fn rms_surface_distance(a: &Geometry, b_scene: &Scene, b: &Geometry) -> Option<f64> {
    let surface = target_from_geometry(b_scene, b, 6).ok()?;
    let bvh = Bvh::new(&surface);
    let (mut sum, mut n) = (0.0, 0usize);
    for p in a.members.iter().flatten() {
        let d = bvh.closest(*p).distance;
        sum += d * d;
        n += 1;
    }
    (n > 0).then(|| (sum / n as f64).sqrt())
}

/// The median, 99th percentile and largest of a set of samples (nearest rank).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Percentiles {
    /// The percentiles of `samples` (NaNs left out); `None` when there is none.
    pub fn of(samples: &[f64]) -> Option<Percentiles> {
        let mut s: Vec<f64> = samples.iter().copied().filter(|x| !x.is_nan()).collect();
        if s.is_empty() {
            return None;
        }
        s.sort_by(f64::total_cmp);
        let rank = |p: f64| s[((p * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
        Some(Percentiles {
            p50: rank(0.50),
            p99: rank(0.99),
            max: s[s.len() - 1],
        })
    }

    /// The same percentiles scaled (e.g. seconds to milliseconds).
    pub fn scaled(self, factor: f64) -> Percentiles {
        Percentiles {
            p50: self.p50 * factor,
            p99: self.p99 * factor,
            max: self.max * factor,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let s: Vec<f64> = (1..=100).map(f64::from).collect();
        let p = Percentiles::of(&s).unwrap();
        assert_eq!((p.p50, p.p99, p.max), (50.0, 99.0, 100.0));
        let p = Percentiles::of(&[3.0, f64::NAN, 1.0, 2.0]).unwrap();
        assert_eq!((p.p50, p.p99, p.max), (2.0, 3.0, 3.0));
        assert_eq!(Percentiles::of(&[]), None);
    }

    #[test]
    fn rms_distance_of_shifted_geometry() {
        let a = Geometry {
            members: vec![vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]],
            ..Default::default()
        };
        let mut b = a.clone();
        b.members[0][1][2] = 0.002;
        // One of two points moved by 2 mm: rms sqrt(4e-6 / 2).
        assert!((rms_distance(&a, &b).unwrap() - (2e-6f64).sqrt()).abs() < 1e-15);
        b.members[0].pop();
        assert_eq!(rms_distance(&a, &b), None);
        let mut c = a.clone();
        c.vertices = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let mut d = c.clone();
        d.vertices[0][1] = 0.003;
        assert!((rms_vertex_distance(&c, &d).unwrap() - (4.5e-6f64).sqrt()).abs() < 1e-15);
        d.vertices.pop();
        assert_eq!(rms_vertex_distance(&c, &d), None);
    }
}
