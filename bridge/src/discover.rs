//! A scene from the mesh's cabling alone: which T-Modules meet at which vertices and which
//! four make a face, read from the neighbour tables, with a start geometry laid out from the
//! members' lengths (the paper's future work: the topology found without manual input).
//!
//! It rests on the cabling convention of [`crate::matching`]: a module's port `k` is cabled
//! to its `k`-th wing edge (left previous, left next, right previous, right next), so ports
//! 0 and 3 are at its end a, 1 and 2 at its end b, and a cable always joins a module's
//! "previous" port (0, 2) to a neighbour's "next" port (1, 3) around the face they share.
//! Each module becomes a scene edge oriented as the module is installed (end a at the edge's
//! first vertex), so the IDs per edge are the bridge's frame order with no module reversed.
//!
//! What the cabling cannot say, the caller does: which module ends the anchors hold (a face
//! whose modules leave an open chain of three between two anchors is closed by a frame side;
//! one of two, by two frame sides and a frame corner, as the paper's wall has), and how long
//! the members are (from a first sweep, or a nominal length) for the layout
//! ([`meshtwin::layout`]). The anchors' positions in the layout are where the lengths put
//! them, not where the room has them: measure them and edit the scene before reconstructing.

use std::collections::{BTreeMap, HashMap};
use std::fmt;

use meshtwin::layout::{Layout, LayoutOptions, lay_out};
use meshtwin::{ModuleParams, Scene, Sensors, Topology};
use meshtwin_firmware::packet::UART_PORTS;

use crate::MeshMap;

/// One end of a module: `A` at its ports 0 and 3, `B` at its ports 1 and 2.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum End {
    /// End a (ports 0 and 3): the scene edge's first vertex.
    A,
    /// End b (ports 1 and 2): the scene edge's second vertex.
    B,
}

impl End {
    fn of_port(port: usize) -> End {
        if port == 0 || port == 3 {
            End::A
        } else {
            End::B
        }
    }
}

impl fmt::Display for End {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            End::A => "a",
            End::B => "b",
        })
    }
}

/// What [`discover`] is told beside the map.
#[derive(Clone, Debug, PartialEq)]
pub struct DiscoverOptions {
    /// Module ends held by anchors, by module ID.
    pub anchors: Vec<(u64, End)>,
    /// Member lengths by module ID, metres (vertex centre to vertex centre), for the layout.
    pub lengths: BTreeMap<u64, f64>,
    /// The length of a module `lengths` does not give. Default: the middle of the module
    /// range (0.39 m with the paper's modules).
    pub default_length: Option<f64>,
    /// Which bands the modules sense.
    pub sensors: Sensors,
    /// The modules' parameters.
    pub module: ModuleParams,
    /// How the start geometry is laid out.
    pub layout: LayoutOptions,
}

impl Default for DiscoverOptions {
    fn default() -> Self {
        DiscoverOptions {
            anchors: Vec::new(),
            lengths: BTreeMap::new(),
            default_length: None,
            sensors: Sensors::OuterInner,
            module: ModuleParams::default(),
            layout: LayoutOptions::default(),
        }
    }
}

/// Something the cabling says that the scene leaves out or cannot hold; the scene is still
/// made from the rest.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DiscoverNote {
    /// A cable the far module's table does not show back (it names another module or port).
    OneSided {
        /// Module and port whose table lists the cable.
        module: u64,
        /// Its port.
        port: u8,
        /// The far module and port it names.
        far: (u64, u8),
        /// What the far module's table has on that port.
        far_sees: Option<(u64, u8)>,
    },
    /// A cable between two "previous" or two "next" ports: not the cabling convention (a
    /// module installed mirrored, or a cable on the wrong port), so it is left out.
    AgainstConvention {
        /// One end.
        module: u64,
        /// Its port.
        port: u8,
        /// The other end.
        far: (u64, u8),
    },
    /// A cable to a module the map did not reach (beyond the longest route).
    Unreached {
        /// Module whose table lists the cable.
        module: u64,
        /// Its port.
        port: u8,
        /// The module it names.
        far: u64,
    },
    /// Modules that go part of the way round a face: a module missing, or a frame side
    /// between ends that are not anchored. No face is made there.
    OpenFace {
        /// The modules in order round the face.
        modules: Vec<u64>,
    },
    /// A face closed by the frame between two anchors.
    FrameFace {
        /// The modules in order round the face.
        modules: Vec<u64>,
        /// Frame sides added (1, or 2 with a frame corner).
        frame_sides: usize,
    },
}

impl fmt::Display for DiscoverNote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DiscoverNote::OneSided {
                module,
                port,
                far,
                far_sees,
            } => {
                write!(
                    f,
                    "module {module:#x} port {port} lists module {:#x} port {}, whose table has ",
                    far.0, far.1
                )?;
                match far_sees {
                    Some((m, p)) => write!(f, "module {m:#x} port {p} there: cable left out"),
                    None => f.write_str("nothing there: cable left out"),
                }
            }
            DiscoverNote::AgainstConvention { module, port, far } => write!(
                f,
                "module {module:#x} port {port} is cabled to module {:#x} port {}: two {} ports, \
                 against the cabling convention (a module mirrored, or a plug on the wrong \
                 port); cable left out",
                far.0,
                far.1,
                if port % 2 == 0 { "previous" } else { "next" }
            ),
            DiscoverNote::Unreached { module, port, far } => write!(
                f,
                "module {module:#x} port {port} lists module {far:#x}, which the map did not \
                 reach: cable left out"
            ),
            DiscoverNote::OpenFace { modules } => write!(
                f,
                "modules {} go part of the way round a face (a module missing, or a frame side \
                 between ends not given as anchors): no face made",
                ids(modules)
            ),
            DiscoverNote::FrameFace {
                modules,
                frame_sides,
            } => write!(
                f,
                "modules {} closed into a face by {frame_sides} frame side{} between anchors",
                ids(modules),
                if *frame_sides == 1 { "" } else { "s" }
            ),
        }
    }
}

fn ids(modules: &[u64]) -> String {
    modules
        .iter()
        .map(|m| format!("{m:#x}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why no scene could be made.
#[derive(Debug, thiserror::Error)]
pub enum DiscoverError {
    /// The map holds no module.
    #[error("the map holds no module")]
    Empty,
    /// An anchor names a module the map does not hold.
    #[error("anchor {id:#x}:{end}: no such module in the map")]
    UnknownAnchor {
        /// The module ID given.
        id: u64,
        /// The end given.
        end: End,
    },
    /// The cables join a module's two ends into one vertex.
    #[error("module {0:#x}: its cables put both its ends at one vertex")]
    BothEndsOneVertex(u64),
    /// The cables go round a face of other than four modules: not a quad mesh.
    #[error("modules {} go round a face of {} modules: T-Modules make quads", ids(.0), .0.len())]
    NotQuad(Vec<u64>),
    /// A length for the layout that is not a positive number of metres.
    #[error("module {id:#x}: length {length} m is not a positive number")]
    BadLength {
        /// The module ID.
        id: u64,
        /// The length given.
        length: f64,
    },
    /// The scene the cabling gives is refused by the library (named in the message).
    #[error("the discovered scene: {0}")]
    Scene(#[from] meshtwin::Error),
}

/// A scene found from the cabling.
#[derive(Clone, Debug)]
pub struct Discovered {
    /// The scene: one edge per module, oriented as installed; the anchors given; the start
    /// geometry laid out from the lengths.
    pub scene: Scene,
    /// Module ID per scene edge: the frame order (`meshtwin bridge --ids`), none reversed.
    pub ids: Vec<u64>,
    /// The layout's own report (how well it holds the lengths, flat or curved).
    pub layout: Layout,
    /// What the cabling says that the scene leaves out or adds.
    pub notes: Vec<DiscoverNote>,
}

/// Side of a module: its left face (the loop runs a to b) or its right face (b to a).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Side {
    Left,
    Right,
}

/// Union-find over module ends.
struct Ends {
    parent: Vec<usize>,
}

impl Ends {
    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }
    fn union(&mut self, a: usize, b: usize) {
        let (a, b) = (self.find(a), self.find(b));
        if a != b {
            self.parent[a.max(b)] = a.min(b);
        }
    }
}

/// Makes a scene from `map`'s neighbour tables (see the module docs for the convention).
pub fn discover(map: &MeshMap, options: &DiscoverOptions) -> Result<Discovered, DiscoverError> {
    let modules: Vec<u64> = map.modules.keys().copied().collect();
    if modules.is_empty() {
        return Err(DiscoverError::Empty);
    }
    let index: HashMap<u64, usize> = modules.iter().enumerate().map(|(i, &m)| (m, i)).collect();
    let mut notes = Vec::new();
    // cable[i][p]: the accepted far (module index, port) of module i's port p.
    let mut cable: Vec<[Option<(usize, usize)>; UART_PORTS]> =
        vec![[None; UART_PORTS]; modules.len()];
    for (i, &m) in modules.iter().enumerate() {
        for (p, n) in map.modules[&m].neighbours.ports.iter().enumerate() {
            let Some(n) = n else { continue };
            let Some(&j) = index.get(&n.id) else {
                notes.push(DiscoverNote::Unreached {
                    module: m,
                    port: p as u8,
                    far: n.id,
                });
                continue;
            };
            let q = n.port as usize;
            let far_table = &map.modules[&n.id].neighbours;
            let back = far_table.ports.get(q).copied().flatten();
            let far_has_table = far_table.ports.iter().any(Option::is_some);
            let agrees = back.is_some_and(|b| b.id == m && b.port as usize == p);
            if q >= UART_PORTS || (far_has_table && !agrees) {
                // Reported once, from the end whose table lists it.
                notes.push(DiscoverNote::OneSided {
                    module: m,
                    port: p as u8,
                    far: (n.id, n.port),
                    far_sees: back.map(|b| (b.id, b.port)),
                });
                continue;
            }
            if (p + q).is_multiple_of(2) {
                if (m, p) < (n.id, q) || !agrees {
                    notes.push(DiscoverNote::AgainstConvention {
                        module: m,
                        port: p as u8,
                        far: (n.id, n.port),
                    });
                }
                continue;
            }
            if cable[j][q].is_some_and(|c| c != (i, p)) {
                // Two tables name one port of a module that has none of its own.
                notes.push(DiscoverNote::OneSided {
                    module: m,
                    port: p as u8,
                    far: (n.id, n.port),
                    far_sees: None,
                });
                continue;
            }
            cable[i][p] = Some((j, q));
            // A far module without a table (reached, not expanded) gets the cable's other end.
            cable[j][q] = Some((i, p));
        }
    }
    let slot = |i: usize, end: End| 2 * i + usize::from(end == End::B);
    let mut ends = Ends {
        parent: (0..2 * modules.len()).collect(),
    };
    for (i, ports) in cable.iter().enumerate() {
        for (p, c) in ports.iter().enumerate() {
            if let Some((j, q)) = *c {
                ends.union(slot(i, End::of_port(p)), slot(j, End::of_port(q)));
            }
        }
    }
    // Vertices numbered in the order of their first module end.
    let mut vertex_of_root: HashMap<usize, usize> = HashMap::new();
    let vertex: Vec<usize> = (0..2 * modules.len())
        .map(|s| {
            let root = ends.find(s);
            let next = vertex_of_root.len();
            *vertex_of_root.entry(root).or_insert(next)
        })
        .collect();
    let mut vertex_count = vertex_of_root.len();
    for (i, &m) in modules.iter().enumerate() {
        if vertex[slot(i, End::A)] == vertex[slot(i, End::B)] {
            return Err(DiscoverError::BothEndsOneVertex(m));
        }
    }
    let mut anchors = Vec::new();
    for &(id, end) in &options.anchors {
        let Some(&i) = index.get(&id) else {
            return Err(DiscoverError::UnknownAnchor { id, end });
        };
        anchors.push(vertex[slot(i, end)]);
    }
    anchors.sort_unstable();
    anchors.dedup();

    // Faces: round each side by the "next" ports (left: port 1, right: port 3).
    let next = |i: usize, side: Side| -> Option<(usize, Side)> {
        let port = if side == Side::Left { 1 } else { 3 };
        cable[i][port].map(|(j, q)| (j, if q == 0 { Side::Left } else { Side::Right }))
    };
    let prev = |i: usize, side: Side| -> Option<(usize, Side)> {
        let port = if side == Side::Left { 0 } else { 2 };
        cable[i][port].map(|(j, q)| (j, if q == 1 { Side::Left } else { Side::Right }))
    };
    // The vertex a module's side starts from, going round its face.
    let start = |i: usize, side: Side| -> usize {
        vertex[slot(i, if side == Side::Left { End::A } else { End::B })]
    };
    let finish = |i: usize, side: Side| -> usize {
        vertex[slot(i, if side == Side::Left { End::B } else { End::A })]
    };
    let is_anchor = |v: usize| anchors.binary_search(&v).is_ok();
    let mut seen: std::collections::HashSet<(usize, Side)> = std::collections::HashSet::new();
    let mut faces: Vec<[usize; 4]> = Vec::new();
    let mut corner_anchors = Vec::new();
    for i in 0..modules.len() {
        for side in [Side::Left, Side::Right] {
            if seen.contains(&(i, side)) {
                continue;
            }
            // Back to the chain's first module, or round a closed loop to where it started.
            let mut first = (i, side);
            let mut closed = false;
            let mut steps = 0;
            while let Some(p) = prev(first.0, first.1) {
                steps += 1;
                if p == (i, side) || steps > 2 * modules.len() {
                    closed = true;
                    break;
                }
                first = p;
            }
            if closed {
                first = (i, side);
            }
            let mut chain = vec![first];
            seen.insert(first);
            let mut at = first;
            while let Some(n) = next(at.0, at.1) {
                if n == first || seen.contains(&n) || chain.len() > modules.len() {
                    break;
                }
                seen.insert(n);
                chain.push(n);
                at = n;
            }
            let names: Vec<u64> = chain.iter().map(|&(j, _)| modules[j]).collect();
            if closed {
                if chain.len() != 4 {
                    return Err(DiscoverError::NotQuad(names));
                }
                faces.push([0, 1, 2, 3].map(|k| start(chain[k].0, chain[k].1)));
                continue;
            }
            let (a, b) = (start(chain[0].0, chain[0].1), finish(at.0, at.1));
            match chain.len() {
                1 => {} // a side with no face: the mesh's border
                3 if a != b && is_anchor(a) && is_anchor(b) => {
                    let v = [0, 1, 2].map(|k| start(chain[k].0, chain[k].1));
                    faces.push([v[0], v[1], v[2], b]);
                    notes.push(DiscoverNote::FrameFace {
                        modules: names,
                        frame_sides: 1,
                    });
                }
                2 if a != b && is_anchor(a) && is_anchor(b) => {
                    let corner = vertex_count;
                    vertex_count += 1;
                    let m = start(chain[1].0, chain[1].1);
                    faces.push([a, m, b, corner]);
                    corner_anchors.push(corner);
                    notes.push(DiscoverNote::FrameFace {
                        modules: names,
                        frame_sides: 2,
                    });
                }
                _ => notes.push(DiscoverNote::OpenFace { modules: names }),
            }
        }
    }
    anchors.extend(corner_anchors);
    anchors.sort_unstable();

    let edges: Vec<[usize; 2]> = (0..modules.len())
        .map(|i| [vertex[slot(i, End::A)], vertex[slot(i, End::B)]])
        .collect();
    let nominal = options
        .default_length
        .unwrap_or((options.module.min_length + options.module.max_length) / 2.0);
    let mut lengths = Vec::with_capacity(modules.len());
    for &m in &modules {
        let l = options.lengths.get(&m).copied().unwrap_or(nominal);
        if !(l.is_finite() && l > 0.0) {
            return Err(DiscoverError::BadLength { id: m, length: l });
        }
        lengths.push(l);
    }
    // The topology alone first, for the layout; then the scene at the laid-out vertices.
    let anchor_set = anchors.clone();
    let topology = Topology::with_frame(vertex_count, Some(&edges), &faces, &|a, b| {
        anchor_set.binary_search(&a).is_ok() && anchor_set.binary_search(&b).is_ok()
    })
    .map_err(|e| meshtwin::Error::invalid("discovered topology", e.to_string()))?;
    let layout = lay_out(&topology, &lengths, &options.layout)?;
    let scene = Scene::new(
        layout.positions.clone(),
        Some(&edges),
        &faces,
        anchors,
        options.sensors,
        options.module.clone(),
    )?;
    Ok(Discovered {
        scene,
        ids: modules,
        layout,
        notes,
    })
}
