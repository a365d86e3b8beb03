//! The plain description of a mesh: modules with IDs and, per module, which (module, port)
//! each of its four ports is cabled to; and the quad-grid constructor.

use meshtwin_firmware::packet::{ModuleKind, UART_PORTS};
use serde::{Deserialize, Serialize};

/// The far end of a cable.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct PortLink {
    /// Index of the far module in [`Topology::modules`].
    pub module: usize,
    /// Far module's port, 0..=3.
    pub port: u8,
}

/// One T-Module of a topology.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModuleSpec {
    /// 64-bit module ID.
    pub id: u64,
    /// Sensing or actuated.
    pub kind: ModuleKind,
    /// Cable on each UART port.
    pub ports: [Option<PortLink>; UART_PORTS],
}

/// A grid edge (T-Module) between two vertices, `(row, col)`; `a` is the first vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct GridEdge {
    /// First vertex.
    pub a: (usize, usize),
    /// Second vertex.
    pub b: (usize, usize),
}

/// A mesh to simulate.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Topology {
    /// Modules; cables refer to them by index.
    pub modules: Vec<ModuleSpec>,
    /// Index of the relay (the module with the USB link).
    pub relay: usize,
    /// For grid topologies, the vertices of each module (same order as `modules`).
    pub edges: Option<Vec<GridEdge>>,
}

/// What is wrong with a topology.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TopologyError {
    /// No module at all.
    #[error("topology has no module")]
    Empty,
    /// The relay index is out of range.
    #[error("relay index {relay} out of range (modules: {count})")]
    Relay {
        /// Relay index.
        relay: usize,
        /// Number of modules.
        count: usize,
    },
    /// A cable names a module or port that does not exist.
    #[error("module {module} port {port}: far end {far_module}:{far_port} does not exist")]
    Dangling {
        /// Module index.
        module: usize,
        /// Port.
        port: u8,
        /// Far module index.
        far_module: usize,
        /// Far port.
        far_port: u8,
    },
    /// A cable is not listed the same way from its other end.
    #[error("module {module} port {port}: the far end does not point back")]
    Asymmetric {
        /// Module index.
        module: usize,
        /// Port.
        port: u8,
    },
    /// Two modules share an ID.
    #[error("module ID {0:#018x} used twice")]
    DuplicateId(u64),
}

/// A module ID in the style of an RP2040 flash unique ID, derived from an index.
pub fn module_id(index: usize) -> u64 {
    0xE660_0000_0000_0000 | (index as u64).wrapping_mul(0x9E37_79B9) & 0x0000_FFFF_FFFF_FFFF
}

impl Topology {
    /// Checks indices, symmetry and IDs.
    pub fn validate(&self) -> Result<(), TopologyError> {
        if self.modules.is_empty() {
            return Err(TopologyError::Empty);
        }
        if self.relay >= self.modules.len() {
            return Err(TopologyError::Relay {
                relay: self.relay,
                count: self.modules.len(),
            });
        }
        let mut ids = std::collections::HashSet::new();
        for (i, m) in self.modules.iter().enumerate() {
            if !ids.insert(m.id) {
                return Err(TopologyError::DuplicateId(m.id));
            }
            for (p, l) in m.ports.iter().enumerate() {
                let Some(l) = l else { continue };
                let far = self
                    .modules
                    .get(l.module)
                    .filter(|_| (l.port as usize) < UART_PORTS)
                    .ok_or(TopologyError::Dangling {
                        module: i,
                        port: p as u8,
                        far_module: l.module,
                        far_port: l.port,
                    })?;
                if far.ports[l.port as usize]
                    != Some(PortLink {
                        module: i,
                        port: p as u8,
                    })
                {
                    return Err(TopologyError::Asymmetric {
                        module: i,
                        port: p as u8,
                    });
                }
            }
        }
        Ok(())
    }

    /// A quad grid of `rows` x `cols` vertices whose edges are the T-Modules (horizontal edges
    /// first, row by row, then vertical ones). Two modules are cabled when they share a vertex
    /// and a face (the paper's winged-edge rule): the perpendicular edges at each end, so each
    /// module has up to four neighbours. Port = 2 x end + side: end 0 at vertex `a`, 1 at
    /// vertex `b`; side 0 toward the face above (horizontal) or to the left (vertical), side 1
    /// below or to the right. The relay is the bottom-row horizontal edge nearest the middle
    /// (a perimeter module, as in the paper).
    pub fn quad_grid(rows: usize, cols: usize) -> Topology {
        Self::quad_grid_where(rows, cols, |_| true)
    }

    /// [`Topology::quad_grid`] with only the edges `keep` accepts as T-Modules (the others
    /// are rigid frame, not modules: their neighbours have no cable there). The relay is the
    /// bottom-row horizontal edge nearest the middle when it is kept, else module 0.
    pub fn quad_grid_where(rows: usize, cols: usize, keep: impl Fn(&GridEdge) -> bool) -> Topology {
        let mut edges = Vec::new();
        for r in 0..rows {
            for c in 0..cols.saturating_sub(1) {
                edges.push(GridEdge {
                    a: (r, c),
                    b: (r, c + 1),
                });
            }
        }
        for r in 0..rows.saturating_sub(1) {
            for c in 0..cols {
                edges.push(GridEdge {
                    a: (r, c),
                    b: (r + 1, c),
                });
            }
        }
        edges.retain(|e| keep(e));
        let index: std::collections::HashMap<GridEdge, usize> =
            edges.iter().enumerate().map(|(i, e)| (*e, i)).collect();
        let find = |a: (usize, usize), b: (usize, usize)| index.get(&GridEdge { a, b }).copied();
        // (neighbour edge, port at this edge) for each edge.
        let port_of = |e: &GridEdge, other: &GridEdge| -> u8 {
            let shared = if other.a == e.a || other.b == e.a {
                e.a
            } else {
                e.b
            };
            let end = if shared == e.a { 0 } else { 1 };
            let horizontal = e.a.0 == e.b.0;
            let o = if other.a == shared { other.b } else { other.a };
            let side = if horizontal {
                if o.0 < shared.0 { 0 } else { 1 }
            } else if o.1 < shared.1 {
                0
            } else {
                1
            };
            2 * end + side
        };
        let mut modules: Vec<ModuleSpec> = (0..edges.len())
            .map(|i| ModuleSpec {
                id: module_id(i),
                kind: ModuleKind::Sensing,
                ports: [None; UART_PORTS],
            })
            .collect();
        for (i, e) in edges.iter().enumerate() {
            let horizontal = e.a.0 == e.b.0;
            let mut ns = Vec::new();
            for v in [e.a, e.b] {
                if horizontal {
                    if v.0 > 0 {
                        ns.extend(find((v.0 - 1, v.1), v));
                    }
                    ns.extend(find(v, (v.0 + 1, v.1)));
                } else {
                    if v.1 > 0 {
                        ns.extend(find((v.0, v.1 - 1), v));
                    }
                    ns.extend(find(v, (v.0, v.1 + 1)));
                }
            }
            for j in ns {
                let p = port_of(e, &edges[j]);
                let q = port_of(&edges[j], e);
                modules[i].ports[p as usize] = Some(PortLink { module: j, port: q });
            }
        }
        let relay = if rows > 1 && cols > 1 {
            let c = (cols - 1) / 2;
            find((rows - 1, c), (rows - 1, c + 1)).unwrap_or(0)
        } else {
            0
        };
        Topology {
            modules,
            relay,
            edges: Some(edges),
        }
    }

    /// The paper's wall as `meshtwin::generate::wall()` builds it: a 7 x 6 vertex grid framed
    /// on the top and both sides, the frame rigid there (its edges are not modules), 54
    /// T-Modules; the relay on the free bottom row.
    pub fn paper_wall() -> Topology {
        let (rows, cols) = (7, 6);
        Self::quad_grid_where(rows, cols, |e| {
            let horizontal = e.a.0 == e.b.0;
            if horizontal {
                e.a.0 != 0
            } else {
                e.a.1 != 0 && e.a.1 != cols - 1
            }
        })
    }

    /// The module of the grid edge from vertex `a` to vertex `b` (row, column), if it is one.
    pub fn grid_module(&self, a: (usize, usize), b: (usize, usize)) -> Option<usize> {
        self.edges
            .as_ref()?
            .iter()
            .position(|e| *e == GridEdge { a, b })
    }

    /// The paper's wall: no rows x cols vertex grid has exactly 54 edges ((2r-1)(2c-1) = 109 is
    /// prime), so this is the 6 x 6 vertex grid (5 x 5 faces, 60 T-Modules) whose top row and
    /// sides give the paper's 16 anchor vertices; 6 modules more than the paper's 54.
    pub fn wall() -> Topology {
        Self::quad_grid(6, 6)
    }

    /// Exactly 1 000 T-Modules: a 15 x 35 vertex grid (15*34 + 14*35 = 1 000 edges).
    pub fn thousand() -> Topology {
        Self::quad_grid(15, 35)
    }

    /// Number of cabled UART ports of module `i`.
    pub fn degree(&self, i: usize) -> usize {
        self.modules[i].ports.iter().filter(|p| p.is_some()).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_are_symmetric_with_winged_edge_neighbours() {
        for (r, c, n) in [(2, 2, 4), (6, 6, 60), (15, 35, 1000), (3, 4, 17)] {
            let t = Topology::quad_grid(r, c);
            assert_eq!(t.modules.len(), n);
            t.validate().unwrap();
        }
        let t = Topology::quad_grid(3, 3);
        // Middle horizontal edge (1,0)-(1,1) is index 2: neighbours are the vertical edges
        // at both ends above and below: (0,0)-(1,0), (1,0)-(2,0), (0,1)-(1,1), (1,1)-(2,1).
        let e = &t.edges.as_ref().unwrap()[2];
        assert_eq!((e.a, e.b), ((1, 0), (1, 1)));
        let ns: Vec<_> = t.modules[2]
            .ports
            .iter()
            .map(|p| p.map(|l| t.edges.as_ref().unwrap()[l.module]))
            .collect();
        assert_eq!(ns[0].map(|e| (e.a, e.b)), Some(((0, 0), (1, 0))));
        assert_eq!(ns[1].map(|e| (e.a, e.b)), Some(((1, 0), (2, 0))));
        assert_eq!(ns[2].map(|e| (e.a, e.b)), Some(((0, 1), (1, 1))));
        assert_eq!(ns[3].map(|e| (e.a, e.b)), Some(((1, 1), (2, 1))));
        // The relay is on the bottom row: only the two ports toward the face above are cabled.
        let w = Topology::wall();
        let e = w.edges.as_ref().unwrap()[w.relay];
        assert_eq!((e.a.0, e.b.0), (5, 5));
        assert_eq!(w.degree(w.relay), 2);
    }

    #[test]
    fn the_paper_wall_has_54_modules_cabled_only_where_modules_meet() {
        let w = Topology::paper_wall();
        assert_eq!(w.modules.len(), 54);
        w.validate().unwrap();
        // The relay sits on the free bottom row, cabled only toward the face above.
        let e = w.edges.as_ref().unwrap()[w.relay];
        assert_eq!((e.a, e.b), ((6, 2), (6, 3)));
        assert_eq!(w.degree(w.relay), 2);
        // A horizontal module with one end on the rigid side: the side's edges are frame,
        // so only the two ports at its inner end are cabled.
        let m = w.grid_module((1, 0), (1, 1)).unwrap();
        assert_eq!(w.degree(m), 2);
        // An interior module has all four.
        let m = w.grid_module((3, 2), (3, 3)).unwrap();
        assert_eq!(w.degree(m), 4);
        assert_eq!(w.grid_module((0, 0), (0, 1)), None);
    }

    #[test]
    fn bad_topologies_are_rejected_with_the_place() {
        let mut t = Topology::quad_grid(2, 3);
        t.modules[0].ports[1] = Some(PortLink {
            module: 99,
            port: 0,
        });
        assert!(matches!(
            t.validate(),
            Err(TopologyError::Dangling {
                module: 0,
                port: 1,
                ..
            })
        ));
        let mut t = Topology::quad_grid(3, 3);
        let l = t.modules[2].ports[0].unwrap();
        t.modules[l.module].ports[l.port as usize] = None;
        assert_eq!(
            t.validate(),
            Err(TopologyError::Asymmetric { module: 2, port: 0 })
        );
    }

    #[test]
    fn a_topology_is_a_plain_json_description() {
        let t = Topology::quad_grid(2, 3);
        let json = serde_json::to_string(&t).unwrap();
        let back: Topology = serde_json::from_str(&json).unwrap();
        assert_eq!(back, t);
        // Hand-written: two modules cabled port 0 to port 2; the relay is module 1.
        let hand = r#"{"modules":[
            {"id":1,"kind":"Sensing","ports":[{"module":1,"port":2},null,null,null]},
            {"id":2,"kind":"Actuated","ports":[null,null,{"module":0,"port":0},null]}],
            "relay":1,"edges":null}"#;
        let t: Topology = serde_json::from_str(hand).unwrap();
        t.validate().unwrap();
        assert_eq!(t.degree(1), 1);
        let bad = hand.replace(r#"{"module":0,"port":0}"#, r#"{"module":0,"port":1}"#);
        let t: Topology = serde_json::from_str(&bad).unwrap();
        assert_eq!(
            t.validate(),
            Err(TopologyError::Asymmetric { module: 0, port: 0 })
        );
    }
}
