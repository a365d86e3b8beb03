//! The mesh's connectivity as a winged-edge structure: each edge (a T-Module) knows its two
//! vertices, its two faces and its four wing edges.
//!
//! Built from quad faces and free edges, and validated: index ranges, self-loops, duplicate
//! edges, non-manifold or inconsistently oriented edges, face sides missing from an explicit
//! edge list, and isolated vertices are each a [`TopologyError`] naming the element.

use std::collections::HashMap;

use thiserror::Error;

/// A problem with a mesh's connectivity, naming the element at fault.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TopologyError {
    /// The mesh has no vertices or no edges.
    #[error("the mesh has no {0}")]
    Empty(&'static str),
    /// An edge refers to a vertex that does not exist.
    #[error("edge {edge}: vertex index {vertex} is out of range (the mesh has {count} vertices)")]
    EdgeVertexOutOfRange {
        /// The edge.
        edge: usize,
        /// The index found.
        vertex: usize,
        /// How many vertices there are.
        count: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face}: vertex index {vertex} is out of range (the mesh has {count} vertices)")]
    FaceVertexOutOfRange {
        /// The face.
        face: usize,
        /// The index found.
        vertex: usize,
        /// How many vertices there are.
        count: usize,
    },
    /// An edge joins a vertex to itself.
    #[error("edge {edge} joins vertex {vertex} to itself")]
    SelfLoop {
        /// The edge.
        edge: usize,
        /// The vertex.
        vertex: usize,
    },
    /// A face names one vertex twice.
    #[error("face {face} names vertex {vertex} more than once")]
    DegenerateFace {
        /// The face.
        face: usize,
        /// The repeated vertex.
        vertex: usize,
    },
    /// Two edges join the same pair of vertices.
    #[error("edge {edge} duplicates edge {first} (both join vertices {a} and {b})")]
    DuplicateEdge {
        /// The later edge.
        edge: usize,
        /// The earlier edge it repeats.
        first: usize,
        /// One vertex.
        a: usize,
        /// The other vertex.
        b: usize,
    },
    /// A face side is not in the explicit edge list.
    #[error("face {face}: its side from vertex {a} to vertex {b} is not among the scene's edges")]
    MissingFaceEdge {
        /// The face.
        face: usize,
        /// Start of the side.
        a: usize,
        /// End of the side.
        b: usize,
    },
    /// More than two faces share an edge, or two faces run along it in the same direction.
    #[error(
        "edge {edge} (vertices {a}-{b}) is non-manifold: face {face} {why} (faces {others:?} already use it)"
    )]
    NonManifold {
        /// The edge.
        edge: usize,
        /// First vertex.
        a: usize,
        /// Second vertex.
        b: usize,
        /// The face that broke it.
        face: usize,
        /// The faces that were already there.
        others: Vec<usize>,
        /// What went wrong.
        why: &'static str,
    },
    /// A vertex belongs to no edge.
    #[error("vertex {0} is isolated: no edge uses it")]
    IsolatedVertex(usize),
}

/// One edge of the winged-edge structure: a T-Module between two vertices.
///
/// The edge runs from `vertices[0]` to `vertices[1]`. Its *left* face is the face whose loop
/// traverses it in that direction, its *right* face the one that traverses it the other way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edge {
    /// First and second vertex.
    pub vertices: [usize; 2],
    /// Left and right face, where there is one.
    pub faces: [Option<usize>; 2],
    /// The four wing edges: in the left face, the edge before this one (ending at
    /// `vertices[0]`) and after it (starting at `vertices[1]`); in the right face, the edge
    /// before it (ending at `vertices[1]`) and after it (starting at `vertices[0]`).
    pub wings: [Option<usize>; 4],
}

/// Index of the wing edge preceding an edge in its left face.
pub const LEFT_PREV: usize = 0;
/// Index of the wing edge following an edge in its left face.
pub const LEFT_NEXT: usize = 1;
/// Index of the wing edge preceding an edge in its right face.
pub const RIGHT_PREV: usize = 2;
/// Index of the wing edge following an edge in its right face.
pub const RIGHT_NEXT: usize = 3;

/// A validated winged-edge mesh topology.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Topology {
    vertex_count: usize,
    edges: Vec<Edge>,
    faces: Vec<[usize; 4]>,
    /// For each face, its four edges in loop order and whether each runs along the loop;
    /// `None` for a frame side (two anchors joined by the rigid frame, not a module).
    face_edges: Vec<[Option<(usize, bool)>; 4]>,
    /// For each vertex, the edges incident to it.
    vertex_edges: Vec<Vec<usize>>,
    /// For each vertex, the faces incident to it.
    vertex_faces: Vec<Vec<usize>>,
}

impl Topology {
    /// Builds a topology from quad faces and an optional explicit edge list.
    ///
    /// With `edges = None` the edges are derived from the faces in this order: for each face
    /// in turn, its sides `(v0,v1), (v1,v2), (v2,v3), (v3,v0)`; each side not yet seen is
    /// appended as a new edge, oriented as first met. With `Some(edges)`, every face side must be
    /// one of the listed edges (in either direction); listed edges on no face are free edges.
    pub fn new(
        vertex_count: usize,
        edges: Option<&[[usize; 2]]>,
        faces: &[[usize; 4]],
    ) -> Result<Self, TopologyError> {
        Self::with_frame(vertex_count, edges, faces, &|_, _| false)
    }

    /// As [`Topology::new`], but a face side missing from an explicit edge list is accepted
    /// where `is_frame(a, b)` says the side belongs to the rigid frame (for a scene: both
    /// its vertices are anchors). Such a side has no edge; the face's other edges have no
    /// wing across it. A vertex `v` with `is_frame(v, v)` (an anchor) may have no edge at all:
    /// a frame corner.
    pub fn with_frame(
        vertex_count: usize,
        edges: Option<&[[usize; 2]]>,
        faces: &[[usize; 4]],
        is_frame: &dyn Fn(usize, usize) -> bool,
    ) -> Result<Self, TopologyError> {
        if vertex_count == 0 {
            return Err(TopologyError::Empty("vertices"));
        }
        for (f, face) in faces.iter().enumerate() {
            for (k, &v) in face.iter().enumerate() {
                if v >= vertex_count {
                    return Err(TopologyError::FaceVertexOutOfRange {
                        face: f,
                        vertex: v,
                        count: vertex_count,
                    });
                }
                if face[..k].contains(&v) {
                    return Err(TopologyError::DegenerateFace { face: f, vertex: v });
                }
            }
        }
        let mut index: HashMap<(usize, usize), usize> = HashMap::new();
        let mut list: Vec<[usize; 2]> = Vec::new();
        let explicit = edges.is_some();
        if let Some(edges) = edges {
            for (e, &[a, b]) in edges.iter().enumerate() {
                for v in [a, b] {
                    if v >= vertex_count {
                        return Err(TopologyError::EdgeVertexOutOfRange {
                            edge: e,
                            vertex: v,
                            count: vertex_count,
                        });
                    }
                }
                if a == b {
                    return Err(TopologyError::SelfLoop { edge: e, vertex: a });
                }
                let key = (a.min(b), a.max(b));
                if let Some(&first) = index.get(&key) {
                    return Err(TopologyError::DuplicateEdge {
                        edge: e,
                        first,
                        a,
                        b,
                    });
                }
                index.insert(key, e);
                list.push([a, b]);
            }
        }
        let mut face_edges = Vec::with_capacity(faces.len());
        for (f, face) in faces.iter().enumerate() {
            let mut fe = [None; 4];
            for k in 0..4 {
                let (a, b) = (face[k], face[(k + 1) % 4]);
                let key = (a.min(b), a.max(b));
                let e = match index.get(&key) {
                    Some(&e) => e,
                    None if explicit && is_frame(a, b) => continue,
                    None if explicit => {
                        return Err(TopologyError::MissingFaceEdge { face: f, a, b });
                    }
                    None => {
                        let e = list.len();
                        list.push([a, b]);
                        index.insert(key, e);
                        e
                    }
                };
                fe[k] = Some((e, list[e] == [a, b]));
            }
            face_edges.push(fe);
        }
        if list.is_empty() {
            return Err(TopologyError::Empty("edges"));
        }
        let mut out: Vec<Edge> = list
            .iter()
            .map(|&vertices| Edge {
                vertices,
                faces: [None, None],
                wings: [None; 4],
            })
            .collect();
        for (f, fe) in face_edges.iter().enumerate() {
            for k in 0..4 {
                let Some((e, forward)) = fe[k] else { continue };
                let prev = fe[(k + 3) % 4].map(|x| x.0);
                let next = fe[(k + 1) % 4].map(|x| x.0);
                let side = if forward { 0 } else { 1 };
                let edge = &mut out[e];
                if let Some(other) = edge.faces[side] {
                    let why = if edge.faces[1 - side].is_some() {
                        "would be a third face on it"
                    } else {
                        "runs along it in the same direction as another face (inconsistent orientation)"
                    };
                    let mut others = vec![other];
                    others.extend(edge.faces[1 - side]);
                    return Err(TopologyError::NonManifold {
                        edge: e,
                        a: edge.vertices[0],
                        b: edge.vertices[1],
                        face: f,
                        others,
                        why,
                    });
                }
                edge.faces[side] = Some(f);
                if forward {
                    // Left face: the loop runs v0 -> v1, so prev ends at v0, next starts at v1.
                    edge.wings[LEFT_PREV] = prev;
                    edge.wings[LEFT_NEXT] = next;
                } else {
                    // Right face: the loop runs v1 -> v0, so prev ends at v1, next starts at v0.
                    edge.wings[RIGHT_PREV] = prev;
                    edge.wings[RIGHT_NEXT] = next;
                }
            }
        }
        let mut vertex_edges = vec![Vec::new(); vertex_count];
        for (e, edge) in out.iter().enumerate() {
            for &v in &edge.vertices {
                vertex_edges[v].push(e);
            }
        }
        if let Some(v) = (0..vertex_count).find(|&v| vertex_edges[v].is_empty() && !is_frame(v, v))
        {
            return Err(TopologyError::IsolatedVertex(v));
        }
        let mut vertex_faces = vec![Vec::new(); vertex_count];
        for (f, face) in faces.iter().enumerate() {
            for &v in face {
                vertex_faces[v].push(f);
            }
        }
        Ok(Topology {
            vertex_count,
            edges: out,
            faces: faces.to_vec(),
            face_edges,
            vertex_edges,
            vertex_faces,
        })
    }

    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.vertex_count
    }

    /// The edges (T-Modules), in scene order.
    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// The quad faces as vertex loops.
    pub fn faces(&self) -> &[[usize; 4]] {
        &self.faces
    }

    /// Each edge's two vertices, in scene order.
    pub fn edge_vertices(&self) -> Vec<[usize; 2]> {
        self.edges.iter().map(|e| e.vertices).collect()
    }

    /// The four edges of face `f` in loop order, each with whether it runs along the loop;
    /// `None` for a frame side.
    ///
    /// # Panics
    /// When `f` is not a face index (`f >= faces().len()`), as slice indexing does.
    pub fn face_edges(&self, f: usize) -> [Option<(usize, bool)>; 4] {
        self.face_edges[f]
    }

    /// The edges incident to vertex `v`.
    ///
    /// # Panics
    /// When `v` is not a vertex index (`v >= vertex_count()`), as slice indexing does.
    pub fn vertex_edges(&self, v: usize) -> &[usize] {
        &self.vertex_edges[v]
    }

    /// The faces incident to vertex `v`.
    ///
    /// # Panics
    /// When `v` is not a vertex index (`v >= vertex_count()`), as slice indexing does.
    pub fn vertex_faces(&self, v: usize) -> &[usize] {
        &self.vertex_faces[v]
    }

    /// The vertex at the other end of edge `e` from `v` (`e`'s first vertex when `v` is not
    /// one of its ends).
    ///
    /// # Panics
    /// When `e` is not an edge index, as slice indexing does.
    pub fn other_vertex(&self, e: usize, v: usize) -> usize {
        let [a, b] = self.edges[e].vertices;
        if a == v { b } else { a }
    }

    /// Two modules are neighbours (in the paper's sense) when they share a vertex and a face:
    /// these are the wing edges. Returns the distinct wing edges of `e`.
    ///
    /// # Panics
    /// When `e` is not an edge index, as slice indexing does.
    pub fn neighbours(&self, e: usize) -> Vec<usize> {
        let mut out: Vec<usize> = self.edges[e].wings.iter().flatten().copied().collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Unit normal at vertex `v` from the incident faces' orientation (the sum of each face's
    /// diagonal cross product), at the given positions. `None` when the vertex has no face,
    /// the faces are degenerate, `v` is not a vertex, or `positions` lacks a corner of one of
    /// its faces.
    pub fn vertex_normal(&self, v: usize, positions: &[[f64; 3]]) -> Option<[f64; 3]> {
        let mut n = [0.0; 3];
        for &f in self.vertex_faces.get(v)? {
            if self.faces[f].iter().any(|&c| c >= positions.len()) {
                return None;
            }
            let fn_ = face_normal_raw(&self.faces[f], positions);
            let len = norm(fn_);
            if len > 0.0 {
                for k in 0..3 {
                    n[k] += fn_[k] / len;
                }
            }
        }
        let len = norm(n);
        (len > 1e-12).then(|| [n[0] / len, n[1] / len, n[2] / len])
    }
}

/// A quad's (unnormalised) normal: the cross product of its diagonals, whose direction follows
/// the right-hand rule on the loop.
pub(crate) fn face_normal_raw(face: &[usize; 4], p: &[[f64; 3]]) -> [f64; 3] {
    let d1 = sub(p[face[2]], p[face[0]]);
    let d2 = sub(p[face[3]], p[face[1]]);
    cross(d1, d2)
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two quads side by side: 0-1-2 on the bottom row, 3-4-5 on the top.
    fn two_quads() -> Vec<[usize; 4]> {
        vec![[0, 1, 4, 3], [1, 2, 5, 4]]
    }

    #[test]
    fn derived_edges_follow_the_documented_order() {
        let t = Topology::new(6, None, &two_quads()).unwrap();
        assert_eq!(
            t.edge_vertices(),
            vec![[0, 1], [1, 4], [4, 3], [3, 0], [1, 2], [2, 5], [5, 4]]
        );
        // The shared edge 1-4 has the first face on its left and the second on its right.
        assert_eq!(t.edges()[1].faces, [Some(0), Some(1)]);
        // Wings of the shared edge: left prev 0-1, left next 4-3; right prev 5-4, right next 1-2.
        assert_eq!(t.edges()[1].wings, [Some(0), Some(2), Some(6), Some(4)]);
        assert_eq!(t.neighbours(1), vec![0, 2, 4, 6]);
        assert_eq!(t.vertex_edges(1), &[0, 1, 4]);
    }

    #[test]
    fn explicit_edges_keep_their_order_and_direction() {
        let edges = [
            [1, 0],
            [4, 1],
            [3, 4],
            [0, 3],
            [2, 1],
            [5, 2],
            [4, 5],
            [0, 5],
        ];
        let t = Topology::new(6, Some(&edges), &two_quads()).unwrap();
        assert_eq!(t.edge_vertices(), edges.to_vec());
        // Edge 0 runs 1 -> 0 against face 0's loop: face 0 is on its right.
        assert_eq!(t.edges()[0].faces, [None, Some(0)]);
        // The free edge 0-5 has no faces and no wings.
        assert_eq!(t.edges()[7].faces, [None, None]);
        assert_eq!(t.edges()[7].wings, [None; 4]);
    }

    #[test]
    fn each_bad_input_names_its_element() {
        let faces = two_quads();
        assert_eq!(
            Topology::new(5, None, &faces),
            Err(TopologyError::FaceVertexOutOfRange {
                face: 1,
                vertex: 5,
                count: 5
            })
        );
        assert_eq!(
            Topology::new(6, None, &[[0, 1, 1, 3]]),
            Err(TopologyError::DegenerateFace { face: 0, vertex: 1 })
        );
        assert_eq!(
            Topology::new(3, Some(&[[0, 1], [2, 2]]), &[]),
            Err(TopologyError::SelfLoop { edge: 1, vertex: 2 })
        );
        assert_eq!(
            Topology::new(3, Some(&[[0, 1], [1, 2], [1, 0]]), &[]),
            Err(TopologyError::DuplicateEdge {
                edge: 2,
                first: 0,
                a: 1,
                b: 0
            })
        );
        assert_eq!(
            Topology::new(3, Some(&[[0, 1], [1, 7]]), &[]),
            Err(TopologyError::EdgeVertexOutOfRange {
                edge: 1,
                vertex: 7,
                count: 3
            })
        );
        assert_eq!(
            Topology::new(4, Some(&[[0, 1], [1, 2]]), &[]),
            Err(TopologyError::IsolatedVertex(3))
        );
        assert!(matches!(
            Topology::new(6, Some(&[[0, 1], [1, 4], [4, 3]]), &faces),
            Err(TopologyError::MissingFaceEdge {
                face: 0,
                a: 3,
                b: 0
            })
        ));
        // Three faces on edge 0-1.
        let fan = [[0, 1, 2, 3], [1, 0, 4, 5], [0, 1, 6, 7]];
        assert!(matches!(
            Topology::new(8, None, &fan),
            Err(TopologyError::NonManifold {
                edge: 0,
                face: 2,
                ..
            })
        ));
        // Two faces running the same way along edge 0-1.
        let flipped = [[0, 1, 2, 3], [0, 1, 4, 5]];
        assert!(matches!(
            Topology::new(6, None, &flipped),
            Err(TopologyError::NonManifold {
                edge: 0,
                face: 1,
                ..
            })
        ));
        assert_eq!(
            Topology::new(0, None, &[]),
            Err(TopologyError::Empty("vertices"))
        );
        assert_eq!(
            Topology::new(2, None, &[]),
            Err(TopologyError::Empty("edges"))
        );
    }

    #[test]
    fn frame_sides_may_be_left_out() {
        // Face 0's side 3-0 joins two frame vertices and is not a module.
        let edges = [[0, 1], [1, 4], [4, 3], [1, 2], [2, 5], [5, 4]];
        let frame = |a: usize, b: usize| [0, 3].contains(&a) && [0, 3].contains(&b);
        let t = Topology::with_frame(6, Some(&edges), &two_quads(), &frame).unwrap();
        assert_eq!(t.face_edges(0)[3], None);
        // Edge 0-1 has no wing across the frame side.
        assert_eq!(t.edges()[0].wings[LEFT_PREV], None);
        assert_eq!(t.edges()[0].wings[LEFT_NEXT], Some(1));
        assert!(matches!(
            Topology::with_frame(6, Some(&edges[1..]), &two_quads(), &frame),
            Err(TopologyError::MissingFaceEdge {
                face: 0,
                a: 0,
                b: 1
            })
        ));
    }

    #[test]
    fn vertex_normals_follow_the_loop_orientation() {
        let p = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [2.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
            [2.0, 1.0, 0.0],
        ];
        let t = Topology::new(6, None, &two_quads()).unwrap();
        for v in 0..6 {
            let n = t.vertex_normal(v, &p).unwrap();
            assert!((n[2] - 1.0).abs() < 1e-12, "vertex {v}: {n:?}");
        }
    }
}
