//! A scene (`meshtwin/scene@1`): the mesh's topology, its starting geometry, its anchors, which
//! bands are sensed and the T-Module parameters.

use std::io::{Read, Write};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::module::ModuleParams;
use crate::topology::Topology;

/// The format tag of a scene document.
pub const SCENE_FORMAT: &str = "meshtwin/scene@1";

/// Coordinates beyond this many metres from the origin are refused as absurd.
pub const MAX_COORDINATE: f64 = 1.0e4;

/// Which bands of each module carry sensors.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Sensors {
    /// Only the outer bands: member lengths, no bend direction.
    #[default]
    #[serde(rename = "outer")]
    Outer,
    /// Outer and inner bands: lengths, bend direction and bend magnitude.
    #[serde(rename = "outer+inner")]
    OuterInner,
}

/// A prior on the bend direction for scenes without inner sensors (the paper: a mesh against
/// a wall bends outward when lengthened).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Prior {
    /// No prior: the starting geometry alone chooses among mirrored shapes.
    #[default]
    None,
    /// Members bulge toward the outer side (the vertex normals' side).
    Outward,
    /// Members bulge toward the inner side.
    Inward,
}

/// The scene document as written on disk.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneDoc {
    format: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    vertices: Vec<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    edges: Option<Vec<[usize; 2]>>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    faces: Vec<[usize; 4]>,
    #[serde(default)]
    anchors: Vec<usize>,
    #[serde(default)]
    sensors: Sensors,
    #[serde(default, skip_serializing_if = "is_default_prior")]
    prior: Prior,
    #[serde(default)]
    module: ModuleParams,
}

fn is_default_prior(p: &Prior) -> bool {
    *p == Prior::None
}

/// A validated scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// A name for people, when given.
    pub name: Option<String>,
    /// Starting vertex centres, metres; anchors hold theirs.
    pub vertices: Vec<[f64; 3]>,
    /// Anchored vertices, sorted.
    pub anchors: Vec<usize>,
    /// Which bands are sensed.
    pub sensors: Sensors,
    /// Bend prior when there are no inner sensors.
    pub prior: Prior,
    /// T-Module parameters.
    pub module: ModuleParams,
    topology: Topology,
}

/// The first coordinate of `p` that is not a finite number within [`MAX_COORDINATE`] of the
/// origin, if any.
pub(crate) fn far_coordinate(p: &[f64; 3]) -> Option<f64> {
    p.iter()
        .copied()
        .find(|c| !c.is_finite() || c.abs() > MAX_COORDINATE)
}

/// The error naming `what` for a coordinate [`far_coordinate`] found.
pub(crate) fn far_coordinate_error(what: String, c: f64) -> Error {
    Error::invalid(
        what,
        format!(
            "coordinate {} is not a finite number within {MAX_COORDINATE} m",
            crate::module::num(c)
        ),
    )
}

impl Scene {
    /// Builds and validates a scene ([`Scene::validate`]); the anchors are sorted. `edges = None` derives the edges from the faces (see
    /// [`Topology::new`] for the order). With explicit edges, a face side joining two anchors
    /// may be left out: it is the rigid frame, not a module.
    pub fn new(
        vertices: Vec<[f64; 3]>,
        edges: Option<&[[usize; 2]]>,
        faces: &[[usize; 4]],
        anchors: Vec<usize>,
        sensors: Sensors,
        module: ModuleParams,
    ) -> Result<Self> {
        let mut sorted = anchors;
        sorted.sort_unstable();
        let is_anchor = |v: usize| sorted.binary_search(&v).is_ok();
        let topology = Topology::with_frame(vertices.len(), edges, faces, &|a, b| {
            is_anchor(a) && is_anchor(b)
        })
        .map_err(|e| Error::invalid("scene", e.to_string()))?;
        let scene = Scene {
            name: None,
            vertices,
            anchors: sorted,
            sensors,
            prior: Prior::None,
            module,
            topology,
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Checks that what [`Scene::new`] checked still holds after the public fields were
    /// changed: one vertex per vertex of the topology, coordinates finite and within
    /// [`MAX_COORDINATE`], anchors sorted, each listed once and in range, every frame side
    /// (fixed when the scene was built) still between two anchors, and valid module
    /// parameters. The library's entry points that take a scene call it first (reconstruction
    /// through [`crate::Frame::check`], [`crate::Geometry::check`] and
    /// [`crate::Geometry::check_layout`], [`crate::Reconstructor::restore`],
    /// [`crate::measure::displaced`], [`crate::inverse::inverse`],
    /// [`crate::buildable::mesh_problems`], [`crate::surface::SceneNet::new`],
    /// [`Scene::write`]): a scene changed into one `Scene::new` refuses is an error there,
    /// never a panic or an answer for another scene. The scene's own accessors
    /// ([`Scene::is_anchor`], [`Scene::edges_outside_module_range`]) assume a valid scene.
    pub fn validate(&self) -> Result<()> {
        let n = self.topology.vertex_count();
        if self.vertices.len() != n {
            return Err(Error::invalid(
                "scene vertices",
                format!(
                    "{} vertices, but the scene was built with {n}: a scene's vertices may \
                     move, not be added or removed",
                    self.vertices.len()
                ),
            ));
        }
        for (i, v) in self.vertices.iter().enumerate() {
            if let Some(c) = far_coordinate(v) {
                return Err(far_coordinate_error(format!("scene vertex {i}"), c));
            }
        }
        if let Some(k) = self.anchors.iter().position(|&a| a >= n) {
            return Err(Error::invalid(
                format!("scene anchor {k}"),
                format!(
                    "vertex index {} is out of range (the scene has {n} vertices)",
                    self.anchors[k]
                ),
            ));
        }
        if let Some(w) = self.anchors.windows(2).find(|w| w[0] >= w[1]) {
            return Err(Error::invalid(
                "scene anchors",
                if w[0] == w[1] {
                    format!("vertex {} is listed twice", w[0])
                } else {
                    format!(
                        "not sorted ({} before {}): keep them in increasing order",
                        w[0], w[1]
                    )
                },
            ));
        }
        for (f, face) in self.topology.faces().iter().enumerate() {
            for (k, side) in self.topology.face_edges(f).iter().enumerate() {
                let (a, b) = (face[k], face[(k + 1) % 4]);
                if side.is_none() && !(self.is_anchor(a) && self.is_anchor(b)) {
                    return Err(Error::invalid(
                        "scene anchors",
                        format!(
                            "face {f}'s side {a}-{b} is the rigid frame, but vertex {} is no \
                             longer an anchor",
                            if self.is_anchor(a) { b } else { a }
                        ),
                    ));
                }
            }
        }
        self.module.validate()
    }

    /// The scene's topology.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }

    /// Number of edges (T-Modules).
    pub fn edge_count(&self) -> usize {
        self.topology.edges().len()
    }

    /// Whether vertex `v` is an anchor.
    pub fn is_anchor(&self, v: usize) -> bool {
        self.anchors.binary_search(&v).is_ok()
    }

    /// The edges whose vertex-to-vertex distance in the scene's own (starting) geometry lies
    /// outside the T-Module's length range (`module.min_length..=module.max_length`), each
    /// with that distance, metres. Not an error: the readings set the lengths, and a start may
    /// be flat or coarse. But anchors hold their scene positions, so a frame whose anchors are
    /// further apart than modules reach cannot be met; and a whole scene outside the range
    /// usually means a file in other units (millimetres) than metres.
    pub fn edges_outside_module_range(&self) -> Vec<(usize, f64)> {
        let (lo, hi) = (self.module.min_length, self.module.max_length);
        self.topology
            .edges()
            .iter()
            .enumerate()
            .filter_map(|(e, edge)| {
                let [a, b] = edge.vertices.map(|v| self.vertices[v]);
                let d =
                    ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
                (d < lo || d > hi).then_some((e, d))
            })
            .collect()
    }

    /// Reads and validates a scene document.
    pub fn read(reader: impl Read) -> Result<Self> {
        let doc: SceneDoc = crate::format::read_tagged(reader, "scene", SCENE_FORMAT)?;
        if doc.edges.is_none() && doc.faces.is_empty() {
            return Err(Error::invalid(
                "scene",
                "neither \"edges\" nor \"faces\" is given",
            ));
        }
        let mut scene = Scene::new(
            doc.vertices,
            doc.edges.as_deref(),
            &doc.faces,
            doc.anchors,
            doc.sensors,
            doc.module,
        )?;
        scene.name = doc.name;
        scene.prior = doc.prior;
        Ok(scene)
    }

    /// Writes the scene document, with its edges listed explicitly, after
    /// [`Scene::validate`].
    pub fn write(&self, writer: impl Write) -> Result<()> {
        self.validate()?;
        let doc = SceneDoc {
            format: SCENE_FORMAT.to_string(),
            name: self.name.clone(),
            vertices: self.vertices.clone(),
            edges: Some(self.topology.edge_vertices()),
            faces: self.topology.faces().to_vec(),
            anchors: self.anchors.clone(),
            sensors: self.sensors,
            prior: self.prior,
            module: self.module.clone(),
        };
        serde_json::to_writer(writer, &doc).map_err(|source| Error::Json {
            what: "scene",
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"format":"meshtwin/scene@1",
        "vertices":[[0,0,0],[0.3,0,0],[0.3,0.3,0],[0,0.3,0]],
        "faces":[[0,1,2,3]],"anchors":[0,1],"sensors":"outer+inner",
        "module":{"segments":2}}"#;

    #[test]
    fn reads_a_scene_and_derives_edges() {
        let s = Scene::read(GOOD.as_bytes()).unwrap();
        assert_eq!(s.edge_count(), 4);
        assert_eq!(s.sensors, Sensors::OuterInner);
        assert_eq!(s.module.segments, 2);
        assert_eq!(s.module.vertex_radius, 0.03);
        assert!(s.is_anchor(1) && !s.is_anchor(2));
        let mut out = Vec::new();
        s.write(&mut out).unwrap();
        let again = Scene::read(out.as_slice()).unwrap();
        assert_eq!(again, s);
        // Saved by an editor that writes a byte-order mark: the same scene.
        let marked = Scene::read(format!("\u{feff}{GOOD}").as_bytes()).unwrap();
        assert_eq!(marked, s);
    }

    #[test]
    fn bad_scenes_are_refused_with_the_element_named() {
        let cases: &[(&str, &str)] = &[
            ("", "EOF"),
            (
                r#"{"format":"meshtwin/scene@2","vertices":[]}"#,
                "meshtwin/scene@2",
            ),
            (r#"{"vertices":[]}"#, "format tag"),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0]],"edges":[[0,1]]}"#,
                "line 1",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,0]],"edges":[[0,2]]}"#,
                "edge 0: vertex index 2 is out of range",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,1e300]],"edges":[[0,1]]}"#,
                "scene vertex 1",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,0]],"edges":[[0,1]],"anchors":[3]}"#,
                "scene anchor 0",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,0]],"edges":[[0,1]],"module":{"segments":0}}"#,
                "segments",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,0]],"edges":[[0,1]],"colour":1}"#,
                "unknown field",
            ),
            (
                r#"{"format":"meshtwin/scene@1","vertices":[[0,0,0],[1,0,0]]}"#,
                "neither",
            ),
        ];
        for (text, needle) in cases {
            let err = Scene::read(text.as_bytes()).unwrap_err().to_string();
            assert!(err.contains(needle), "{text:?}: {err}");
        }
    }

    #[test]
    fn edges_outside_the_module_range_are_listed_with_their_length() {
        let wall = crate::generate::wall();
        assert!(wall.edges_outside_module_range().is_empty());
        // The same wall in millimetres: every module 1000 times too long.
        let mut mm = wall.clone();
        mm.vertices.iter_mut().flatten().for_each(|c| *c *= 1000.0);
        let out = mm.edges_outside_module_range();
        assert_eq!(out.len(), mm.edge_count());
        assert!(out.iter().all(|&(_, d)| d > 100.0));
        // One vertex pulled in: only the edges at it fall short.
        let mut near = wall.clone();
        let v = 2;
        let incident = near.topology().vertex_edges(v).to_vec();
        let towards = near.topology().other_vertex(incident[0], v);
        let t = near.vertices[towards];
        near.vertices[v] = [t[0] + 0.1, t[1], t[2]];
        let out = near.edges_outside_module_range();
        assert!(
            out.iter()
                .any(|&(e, d)| e == incident[0] && (d - 0.1).abs() < 1e-12)
        );
        assert!(out.iter().all(|(e, _)| incident.contains(e)));
    }
}
