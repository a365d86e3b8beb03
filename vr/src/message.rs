//! The `meshtwin/vr@1` messages: a topology once per connection, then geometry updates.

use std::time::{SystemTime, UNIX_EPOCH};

use meshtwin::{Geometry, Scene};
use serde::{Deserialize, Serialize};

use crate::VrError;

/// The format tag every message to and from the page carries.
pub const VR_FORMAT: &str = "meshtwin/vr@1";

/// What the page draws the vertex cylinders' height as, in band spacings (the cylinder holds
/// the outer and the inner band of every module, a band spacing apart).
const CYLINDER_HEIGHT_PER_BAND_SPACING: f64 = 1.4;

/// The topology message, sent first on every connection.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TopologyMsg {
    /// Always [`VR_FORMAT`].
    pub format: String,
    /// Always `"topology"`.
    pub kind: String,
    /// The scene's name, when it has one.
    pub name: Option<String>,
    /// Start positions of the vertex centres, metres.
    pub vertices: Vec<[f64; 3]>,
    /// Each member's (T-Module's) two vertices, in scene order.
    pub members: Vec<[usize; 2]>,
    /// The rigid frame's sides: face sides that are not modules, straight between anchors.
    pub frame: Vec<[usize; 2]>,
    /// Anchored vertices.
    pub anchors: Vec<usize>,
    /// Radius of the vertex cylinders, metres.
    pub vertex_radius: f64,
    /// Height the page draws the vertex cylinders, metres.
    pub cylinder_height: f64,
}

/// A per-member value the page colours the members by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Colouring {
    /// What the value is, for people (shown on the page), e.g. `"extension"`.
    pub label: String,
    /// One value per member, `None` where there is none (drawn grey).
    pub values: Vec<Option<f64>>,
    /// The values drawn blue (`range[0]`) and red (`range[1]`); green between.
    pub range: [f64; 2],
}

impl Colouring {
    /// How far each member is extended within the module's length range (0 shortest, 1
    /// longest), from its polyline's arc length: what the Rerun view colours by.
    pub fn extension(scene: &Scene, geometry: &Geometry) -> Colouring {
        let p = &scene.module;
        let range = (p.max_length - p.min_length).max(1e-9);
        let values = geometry
            .members
            .iter()
            .map(|pts| {
                let len: f64 = pts
                    .windows(2)
                    .map(|w| {
                        let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
                        (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
                    })
                    .sum();
                Some(((len - p.min_length) / range).clamp(0.0, 1.0))
            })
            .collect();
        Colouring {
            label: "extension".into(),
            values,
            range: [0.0, 1.0],
        }
    }

    fn check(&self, members: usize) -> Result<(), VrError> {
        if self.values.len() != members {
            return Err(VrError::Geometry(format!(
                "colouring has {} values for {members} members",
                self.values.len()
            )));
        }
        if !(self.range[0].is_finite() && self.range[1].is_finite())
            || self.range[0] >= self.range[1]
        {
            return Err(VrError::Geometry(format!(
                "colouring range {:?} is not an increasing pair of finite numbers",
                self.range
            )));
        }
        if let Some(i) = self
            .values
            .iter()
            .position(|v| v.is_some_and(|x| !x.is_finite()))
        {
            return Err(VrError::Geometry(format!(
                "colouring value of member {i} is not finite"
            )));
        }
        Ok(())
    }
}

/// A geometry update.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GeometryMsg {
    /// Always [`VR_FORMAT`].
    pub format: String,
    /// Always `"geometry"`.
    pub kind: String,
    /// The update's sequence number, from 1, increasing by one per publish.
    pub seq: u64,
    /// When it was published, milliseconds since the Unix epoch.
    pub sent_ms: f64,
    /// Vertex centres, metres.
    pub vertices: Vec<[f64; 3]>,
    /// Unit axis of each vertex cylinder (the vertex normal of the incident faces).
    pub normals: Vec<[f64; 3]>,
    /// Each member's centreline polyline, metres.
    pub members: Vec<Vec<[f64; 3]>>,
    /// What the members are coloured by.
    pub colour: Colouring,
    /// Whether the solve that made it converged.
    pub converged: bool,
    /// The solve's largest member length error, metres.
    pub max_length_error: f64,
}

/// A message from the page: `shown` after it drew the update `seq`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ClientMsg {
    pub format: String,
    pub kind: String,
    pub seq: u64,
}

pub(crate) fn topology(scene: &Scene) -> TopologyMsg {
    let topo = scene.topology();
    let members = topo.edge_vertices();
    let mut frame = Vec::new();
    for f in topo.faces() {
        for k in 0..4 {
            let (a, b) = (f[k], f[(k + 1) % 4]);
            let known = members
                .iter()
                .chain(frame.iter())
                .any(|e| (e[0] == a && e[1] == b) || (e[0] == b && e[1] == a));
            if !known {
                frame.push([a, b]);
            }
        }
    }
    TopologyMsg {
        format: VR_FORMAT.into(),
        kind: "topology".into(),
        name: scene.name.clone(),
        vertices: scene.vertices.clone(),
        members,
        frame,
        anchors: scene.anchors.clone(),
        vertex_radius: scene.module.vertex_radius,
        cylinder_height: CYLINDER_HEIGHT_PER_BAND_SPACING * scene.module.band_spacing,
    }
}

/// Checks a geometry against the scene and builds its update message.
pub(crate) fn geometry(
    scene: &Scene,
    geometry: &Geometry,
    colour: Colouring,
    seq: u64,
) -> Result<GeometryMsg, VrError> {
    let (nv, nm) = (scene.vertices.len(), scene.edge_count());
    if geometry.vertices.len() != nv || geometry.members.len() != nm {
        return Err(VrError::Geometry(format!(
            "{} vertices and {} members, the scene has {nv} and {nm}",
            geometry.vertices.len(),
            geometry.members.len()
        )));
    }
    if let Some(i) = geometry.members.iter().position(|m| m.len() < 2) {
        return Err(VrError::Geometry(format!(
            "member {i} has fewer than two points"
        )));
    }
    let finite = |p: &[f64; 3]| p.iter().all(|x| x.is_finite());
    if !geometry.vertices.iter().all(finite)
        || !geometry.members.iter().flatten().all(finite)
        || !geometry.residuals.max_length_error.is_finite()
    {
        return Err(VrError::Geometry("a coordinate is not finite".into()));
    }
    colour.check(nm)?;
    let topo = scene.topology();
    let normals = (0..nv)
        .map(|v| {
            topo.vertex_normal(v, &geometry.vertices)
                .unwrap_or([0.0, 0.0, 1.0])
        })
        .collect();
    let sent_ms = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64() * 1e3)
        .unwrap_or(0.0);
    Ok(GeometryMsg {
        format: VR_FORMAT.into(),
        kind: "geometry".into(),
        seq,
        sent_ms,
        vertices: geometry.vertices.clone(),
        normals,
        members: geometry.members.clone(),
        colour,
        converged: geometry.converged,
        max_length_error: geometry.residuals.max_length_error,
    })
}
