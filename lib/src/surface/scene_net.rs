//! A scene's net for a geometry: what [`super::Surface::build`] needs from a scene whose faces
//! may have frame sides (two anchors joined by the rigid frame, not a module).

use std::collections::HashSet;

use super::Net;
use crate::error::{Error, Result};
use crate::{Geometry, Scene};

/// The edges and members of a surface over a scene's faces at a geometry: the scene's modules
/// with the geometry's members, then each frame side once, as a straight three-point member
/// between its two anchors (the frame is rigid and straight).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneNet {
    /// The modules' edges in scene order, then the frame sides.
    pub edges: Vec<[usize; 2]>,
    /// The scene's faces.
    pub faces: Vec<[usize; 4]>,
    /// `members[i]` is edge i's polyline from its first vertex to its second, metres.
    pub members: Vec<Vec<[f64; 3]>>,
    /// How many of the edges are modules (the rest are frame sides).
    pub modules: usize,
}

impl SceneNet {
    /// The net of `scene` at `geometry`, which must have one vertex per scene vertex and one
    /// member per module (any number of points from two: a surface needs no T-Module layout),
    /// each member ending at its edge's vertices ([`Geometry::check_member_ends`]: the
    /// geometry of another scene with the same counts is refused, not patched over).
    pub fn new(scene: &Scene, geometry: &Geometry) -> Result<Self> {
        scene.validate()?;
        let topo = scene.topology();
        let modules = scene.edge_count();
        if geometry.members.len() != modules || geometry.vertices.len() != scene.vertices.len() {
            return Err(Error::invalid(
                "geometry",
                format!(
                    "has {} vertices and {} members; the scene has {} vertices and {modules} \
                     edges: a surface needs one vertex per scene vertex and one member per edge",
                    geometry.vertices.len(),
                    geometry.members.len(),
                    scene.vertices.len()
                ),
            ));
        }
        geometry.check_member_ends(scene)?;
        let mut edges = topo.edge_vertices();
        let mut members = geometry.members.clone();
        let mut framed = HashSet::new();
        for (f, face) in topo.faces().iter().enumerate() {
            for (k, side) in topo.face_edges(f).iter().enumerate() {
                let (a, b) = (face[k], face[(k + 1) % 4]);
                if side.is_none() && framed.insert((a.min(b), a.max(b))) {
                    let (p, q) = (geometry.vertices[a], geometry.vertices[b]);
                    let mid = [0, 1, 2].map(|c| 0.5 * (p[c] + q[c]));
                    edges.push([a, b]);
                    members.push(vec![p, mid, q]);
                }
            }
        }
        Ok(SceneNet {
            edges,
            faces: topo.faces().to_vec(),
            members,
            modules,
        })
    }

    /// The plain data [`super::Surface::build`] takes.
    pub fn net(&self) -> Net<'_> {
        Net {
            edges: &self.edges,
            faces: &self.faces,
            members: &self.members,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::wall;
    use crate::measure::displaced;
    use crate::surface::Surface;

    #[test]
    fn the_wall_with_its_frame_sides_makes_a_surface() {
        let scene = wall();
        let g = displaced(&scene, |_| 0.0).unwrap();
        // Its faces alone lack the frame sides.
        let edges = scene.topology().edge_vertices();
        let bare = Net {
            edges: &edges,
            faces: scene.topology().faces(),
            members: &g.members,
        };
        assert!(Surface::build(&bare).is_err());
        let net = SceneNet::new(&scene, &g).unwrap();
        assert_eq!(net.modules, scene.edge_count());
        // The wall's frame: top and both sides, one side of a face each, each listed once.
        let frame: Vec<[usize; 2]> = net.edges[net.modules..].to_vec();
        assert!(!frame.is_empty());
        let mut seen = HashSet::new();
        assert!(
            frame
                .iter()
                .all(|&[a, b]| seen.insert((a.min(b), a.max(b))))
        );
        assert!(
            frame
                .iter()
                .all(|&[a, b]| scene.is_anchor(a) && scene.is_anchor(b))
        );
        let s = Surface::build(&net.net()).unwrap();
        assert_eq!(s.patches.len(), scene.topology().faces().len());
        let e = SceneNet::new(&scene, &Geometry::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("one member per edge"), "{e}");
    }

    #[test]
    fn a_geometry_whose_members_leave_their_vertices_is_refused() {
        let scene = wall();
        let mut g = displaced(&scene, |_| 0.0).unwrap();
        // Any point count from two passes.
        for m in &mut g.members {
            let (a, b) = (m[0], m[m.len() - 1]);
            *m = vec![a, b];
        }
        assert!(SceneNet::new(&scene, &g).is_ok());
        // A member run backwards, as in a scene whose edges are ordered otherwise.
        g.members[7].reverse();
        let e = SceneNet::new(&scene, &g).unwrap_err().to_string();
        assert!(
            e.contains("geometry member 7") && e.contains("another scene"),
            "{e}"
        );
    }
}
