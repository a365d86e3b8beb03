//! A scene found from the cabling alone: the discovered topology is the scene the mesh was
//! cabled from (vertex for vertex, face for face, frame faces and corners included), on
//! framed, closed and irregular scenes with modules installed both ways; what the cabling
//! leaves out is named; and a frame read from the mesh reconstructs on the discovered scene
//! to the same form as on the original.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use meshtwin::generate::{Grid, Sides, cylinder, obj_scene, wall};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Frame, ModuleParams, Options, Scene, Sensors, reconstruct};
use meshtwin_bridge::{
    DiscoverError, DiscoverNote, DiscoverOptions, End, check_cabling_with_ids, discover,
    map_of_mesh, mesh_of_scene,
};
mod support;
use support::{l_shape, reverse};

use meshtwin_meshsim::topology::{PortLink, Topology};

/// The scene's mesh with every third module reversed, and the options a person would give:
/// the anchors as module ends, and the members' lengths from the scene's start geometry.
fn mesh_and_options(scene: &Scene) -> (Topology, Vec<bool>, DiscoverOptions) {
    let mut t = mesh_of_scene(scene.topology(), 0);
    let mut reversed = vec![false; t.modules.len()];
    for i in (1..t.modules.len()).step_by(3) {
        reverse(&mut t, i);
        reversed[i] = true;
    }
    let edges = scene.topology().edges();
    let mut anchors = Vec::new();
    for &v in &scene.anchors {
        // An anchor with no module (a frame corner) is the discovery's to find.
        if let Some(&e) = scene.topology().vertex_edges(v).first() {
            let first = edges[e].vertices[0] == v;
            let end = if first != reversed[e] { End::A } else { End::B };
            anchors.push((t.modules[e].id, end));
        }
    }
    let lengths: BTreeMap<u64, f64> = edges
        .iter()
        .enumerate()
        .map(|(e, edge)| {
            let [a, b] = edge.vertices.map(|v| scene.vertices[v]);
            let l = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            (t.modules[e].id, l)
        })
        .collect();
    let options = DiscoverOptions {
        anchors,
        lengths,
        sensors: scene.sensors,
        module: scene.module.clone(),
        ..DiscoverOptions::default()
    };
    (t, reversed, options)
}

/// Checks the discovered scene is `scene` with its vertices renumbered; returns the map
/// from the scene's vertices to the discovered ones.
fn assert_same_topology(
    scene: &Scene,
    t: &Topology,
    reversed: &[bool],
    found: &meshtwin_bridge::Discovered,
    what: &str,
) -> Vec<usize> {
    let ours = scene.topology();
    let theirs = found.scene.topology();
    assert_eq!(theirs.edges().len(), ours.edges().len(), "{what}: modules");
    assert_eq!(
        theirs.vertex_count(),
        ours.vertex_count(),
        "{what}: vertices"
    );
    assert_eq!(theirs.faces().len(), ours.faces().len(), "{what}: faces");
    assert_eq!(
        found.scene.anchors.len(),
        scene.anchors.len(),
        "{what}: anchors"
    );
    let edge_of: HashMap<u64, usize> = found
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let mut to = vec![usize::MAX; ours.vertex_count()];
    let set = |to: &mut Vec<usize>, v: usize, w: usize| {
        assert!(
            to[v] == usize::MAX || to[v] == w,
            "{what}: vertex {v} found twice"
        );
        to[v] = w;
    };
    for (e, edge) in ours.edges().iter().enumerate() {
        let k = edge_of[&t.modules[e].id];
        let mut got = theirs.edges()[k].vertices;
        if reversed[e] {
            got.reverse();
        }
        set(&mut to, edge.vertices[0], got[0]);
        set(&mut to, edge.vertices[1], got[1]);
    }
    // Frame corners: the vertex the discovered face puts there.
    let rotations = |f: [usize; 4]| -> BTreeSet<[usize; 4]> {
        (0..4)
            .map(|r| [0, 1, 2, 3].map(|k| f[(k + r) % 4]))
            .collect()
    };
    let theirs_faces: Vec<BTreeSet<[usize; 4]>> =
        theirs.faces().iter().map(|&f| rotations(f)).collect();
    for f in ours.faces() {
        if let Some(k) = (0..4).find(|&k| to[f[k]] == usize::MAX) {
            let known: Vec<usize> = (0..4).filter(|&j| j != k).map(|j| to[f[j]]).collect();
            let hit = theirs
                .faces()
                .iter()
                .find(|g| known.iter().all(|w| g.contains(w)))
                .unwrap_or_else(|| panic!("{what}: no face for the corner of {f:?}"));
            let w = *hit.iter().find(|w| !known.contains(w)).unwrap();
            set(&mut to, f[k], w);
        }
    }
    let distinct: BTreeSet<usize> = to.iter().copied().collect();
    assert_eq!(distinct.len(), to.len(), "{what}: vertices merged");
    for f in ours.faces() {
        let mapped = f.map(|v| to[v]);
        assert!(
            theirs_faces.iter().any(|g| g.contains(&mapped)),
            "{what}: face {f:?} (as {mapped:?}) not found, or turned the other way"
        );
    }
    let anchors: BTreeSet<usize> = scene.anchors.iter().map(|&v| to[v]).collect();
    assert_eq!(
        anchors,
        found.scene.anchors.iter().copied().collect(),
        "{what}: anchors"
    );
    // The discovered scene and its ID list are what the bridge's check of the cabling accepts.
    let (_, mismatches) = check_cabling_with_ids(&found.ids, &map_of_mesh(t), &found.scene);
    assert!(mismatches.is_empty(), "{what}: {mismatches:?}");
    to
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Largest difference between the distances of two vertex pairs in one geometry and the
/// other (the same form whatever rigid motion separates them).
fn form_difference(a: &[[f64; 3]], b: &[[f64; 3]], to: &[usize]) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..a.len() {
        for j in i + 1..a.len() {
            worst = worst.max((dist(a[i], a[j]) - dist(b[to[i]], b[to[j]])).abs());
        }
    }
    worst
}

#[test]
fn discovered_scenes_are_the_scenes_the_meshes_were_cabled_from() {
    let scenes = [
        ("the paper's wall (frame sides and corners)", wall()),
        (
            "a 4 x 6 grid, every side a module",
            Grid::new(4, 6, 0.3, Sides::ALL).build().unwrap(),
        ),
        (
            "a 5 x 5 grid framed on three sides",
            Grid {
                frame_edges_are_rigid: true,
                ..Grid::new(
                    5,
                    5,
                    0.35,
                    Sides {
                        top: true,
                        left: true,
                        right: true,
                        bottom: false,
                    },
                )
            }
            .build()
            .unwrap(),
        ),
        (
            "a cylinder of 3 rings of 8",
            cylinder(3, 8, 0.4, 0.6).unwrap(),
        ),
        ("an L of four quads", l_shape(0.3)),
    ];
    for (what, scene) in &scenes {
        let (t, reversed, options) = mesh_and_options(scene);
        let found = discover(&map_of_mesh(&t), &options).unwrap();
        let to = assert_same_topology(scene, &t, &reversed, &found, what);
        // Only the frame faces are noted, one each.
        let frame_faces = scene
            .topology()
            .faces()
            .iter()
            .enumerate()
            .filter(|(f, _)| scene.topology().face_edges(*f).iter().any(Option::is_none))
            .count();
        assert_eq!(found.notes.len(), frame_faces, "{what}: {:?}", found.notes);
        assert!(
            found
                .notes
                .iter()
                .all(|n| matches!(n, DiscoverNote::FrameFace { .. })),
            "{what}: {:?}",
            found.notes
        );
        // The layout: a flat scene comes out as it stands, up to a rigid motion.
        let flat = scene.vertices.iter().all(|p| p[2] == 0.0);
        assert_eq!(found.layout.flat, flat, "{what}");
        let off = form_difference(&scene.vertices, &found.scene.vertices, &to);
        let limit = if flat { 0.01 } else { 0.05 };
        assert!(off < limit, "{what}: the layout's form is off by {off} m");
    }
}

#[test]
fn a_frame_read_from_the_mesh_reconstructs_on_the_discovered_scene_as_on_the_original() {
    let scene = wall();
    let (t, reversed, options) = mesh_and_options(&scene);
    let found = discover(&map_of_mesh(&t), &options).unwrap();
    let to = assert_same_topology(&scene, &t, &reversed, &found, "wall");
    // A bulge sculpted into the wall, read by every module as installed.
    let shape = displaced(&scene, |p| {
        let (x, y) = (p[0] - 0.9, p[1] - 0.9);
        0.12 * (-(x * x + y * y) / 0.4).exp()
    })
    .unwrap();
    let frame = measure(&scene, &shape).unwrap();
    let edge_of: HashMap<u64, usize> = t
        .modules
        .iter()
        .enumerate()
        .map(|(e, m)| (m.id, e))
        .collect();
    let readings = found
        .ids
        .iter()
        .map(|id| {
            let e = edge_of[id];
            let r = frame.edges[e].clone();
            if reversed[e] {
                r.map(meshtwin_bridge::reversed_reading)
            } else {
                r
            }
        })
        .collect();
    let frame_found = Frame {
        edges: readings,
        ..frame.clone()
    };
    let options = Options::default();
    let ours = reconstruct(&scene, &frame, &options).unwrap();
    let theirs = reconstruct(&found.scene, &frame_found, &options).unwrap();
    assert!(ours.converged && theirs.converged);
    let off = form_difference(&ours.vertices, &theirs.vertices, &to);
    assert!(
        off < 0.005,
        "the two reconstructions' forms differ by {off} m"
    );
}

#[test]
fn what_the_cabling_leaves_out_is_named() {
    let scene = Grid::new(4, 5, 0.3, Sides::ALL).build().unwrap();
    let (mut t, _, mut options) = mesh_and_options(&scene);
    let ids: Vec<u64> = t.modules.iter().map(|m| m.id).collect();
    // A module taken out: its cables gone from its neighbours' ports.
    let gone = 7;
    for p in 0..4 {
        if let Some(l) = t.modules[gone].ports[p].take() {
            t.modules[l.module].ports[l.port as usize] = None;
        }
    }
    let mut map = map_of_mesh(&t);
    map.modules.remove(&ids[gone]);
    options.anchors.retain(|(id, _)| *id != ids[gone]);
    // A module mirrored: its ports 0 and 1 exchanged (a "next" port where a "previous" was).
    let mirrored = 12;
    let table = &mut map.modules.get_mut(&ids[mirrored]).unwrap().neighbours;
    table.ports.swap(0, 1);
    let ports = table.ports;
    for (p, port) in ports.iter().enumerate().take(2) {
        if let Some(n) = port {
            map.modules.get_mut(&n.id).unwrap().neighbours.ports[n.port as usize] =
                Some(meshtwin_firmware::packet::Neighbour {
                    id: ids[mirrored],
                    port: p as u8,
                });
        }
    }
    let found = discover(&map, &options).unwrap();
    let open = found
        .notes
        .iter()
        .filter(|n| matches!(n, DiscoverNote::OpenFace { .. }))
        .count();
    let against: Vec<&DiscoverNote> = found
        .notes
        .iter()
        .filter(|n| matches!(n, DiscoverNote::AgainstConvention { .. }))
        .collect();
    assert!(
        open >= 2,
        "the faces of the missing module: {:?}",
        found.notes
    );
    assert!(!against.is_empty(), "{:?}", found.notes);
    for n in &against {
        assert!(
            n.to_string().contains(&format!("{:#x}", ids[mirrored])),
            "{n}"
        );
    }
    assert_eq!(found.ids.len(), ids.len() - 1);
    assert!(!found.ids.contains(&ids[gone]));
    // A one-sided cable: a table naming a port whose own table names another.
    let mut map = map_of_mesh(&t);
    let a = &mut map.modules.get_mut(&ids[3]).unwrap().neighbours;
    let p = a.ports.iter().position(Option::is_some).unwrap();
    let was = a.ports[p].unwrap();
    a.ports[p] = Some(meshtwin_firmware::packet::Neighbour {
        id: ids[15],
        port: was.port,
    });
    let found = discover(&map, &DiscoverOptions::default()).unwrap();
    assert!(
        found
            .notes
            .iter()
            .any(|n| matches!(n, DiscoverNote::OneSided { module, .. } if *module == ids[3])),
        "{:?}",
        found.notes
    );
}

#[test]
fn discovery_refuses_what_makes_no_scene() {
    let scene = Grid::new(3, 3, 0.3, Sides::ALL).build().unwrap();
    let (t, _, _) = mesh_and_options(&scene);
    let map = map_of_mesh(&t);
    let bad = DiscoverOptions {
        anchors: vec![(0xDEAD, End::A)],
        ..DiscoverOptions::default()
    };
    let e = discover(&map, &bad).unwrap_err();
    assert!(
        matches!(e, DiscoverError::UnknownAnchor { id: 0xDEAD, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("0xdead"), "{e}");
    let id = t.modules[2].id;
    let bad = DiscoverOptions {
        lengths: [(id, f64::NAN)].into(),
        ..DiscoverOptions::default()
    };
    let e = discover(&map, &bad).unwrap_err();
    assert!(e.to_string().contains(&format!("{id:#x}")), "{e}");
    let mut empty = map.clone();
    empty.modules.clear();
    assert!(matches!(
        discover(&empty, &DiscoverOptions::default()),
        Err(DiscoverError::Empty)
    ));
    // A triangle of modules cabled round a face: not a quad mesh, named.
    let obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";
    let quad = obj_scene(
        obj.as_bytes(),
        1.0,
        vec![],
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .unwrap();
    let mut t = mesh_of_scene(quad.topology(), 0);
    // Drop the fourth module and cable the third straight back to the first.
    let (third, first) = (2, 0);
    t.modules.truncate(3);
    for m in &mut t.modules {
        for p in &mut m.ports {
            if p.is_some_and(|l| l.module == 3) {
                *p = None;
            }
        }
    }
    t.modules[third].ports[1] = Some(PortLink {
        module: first,
        port: 0,
    });
    t.modules[first].ports[0] = Some(PortLink {
        module: third,
        port: 1,
    });
    let e = discover(&map_of_mesh(&t), &DiscoverOptions::default()).unwrap_err();
    assert!(
        matches!(e, DiscoverError::NotQuad(ref m) if m.len() == 3),
        "{e}"
    );
}

/// A small deterministic generator (xorshift), so that the test needs no crate of its own.
struct Noise(u64);
impl Noise {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

#[test]
fn any_neighbour_tables_give_a_scene_or_an_error_never_a_panic() {
    use meshtwin_firmware::packet::Neighbour;
    let base = Grid::new(4, 5, 0.3, Sides::ALL).build().unwrap();
    let (t, _, options) = mesh_and_options(&base);
    let clean = map_of_mesh(&t);
    let ids: Vec<u64> = clean.modules.keys().copied().collect();
    let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
    let (mut scenes, mut errors) = (0, 0);
    for round in 0..300 {
        let mut map = clean.clone();
        // A few plugs moved, tables cleared, cables to strangers or to ports beyond the four.
        for _ in 0..1 + noise.below(6) {
            let id = ids[noise.below(ids.len() as u64) as usize];
            let port = noise.below(4) as usize;
            let far = ids[noise.below(ids.len() as u64) as usize];
            let far_port = noise.below(4) as u8;
            let cable = match noise.below(5) {
                0 => None,
                1 => Some(Neighbour {
                    id: noise.next(),
                    port: noise.below(4) as u8,
                }),
                2 => Some(Neighbour {
                    id: far,
                    port: 4 + noise.below(250) as u8,
                }),
                3 => Some(Neighbour {
                    id: far,
                    port: far_port,
                }),
                _ => {
                    // Both ends agree: a cable moved, as a person would move it.
                    let back = Neighbour {
                        id,
                        port: port as u8,
                    };
                    map.modules.get_mut(&far).unwrap().neighbours.ports[far_port as usize] =
                        Some(back);
                    Some(Neighbour {
                        id: far,
                        port: far_port,
                    })
                }
            };
            map.modules.get_mut(&id).unwrap().neighbours.ports[port] = cable;
        }
        if round % 7 == 0 {
            let id = ids[noise.below(ids.len() as u64) as usize];
            map.modules.get_mut(&id).unwrap().neighbours.ports = [None; 4];
        }
        match discover(&map, &options) {
            Ok(found) => {
                scenes += 1;
                assert_eq!(found.ids.len(), found.scene.edge_count());
                assert!(found.scene.vertices.iter().flatten().all(|c| c.is_finite()));
                assert!(found.layout.length_rms.is_finite());
            }
            Err(e) => {
                errors += 1;
                assert!(!e.to_string().is_empty());
            }
        }
    }
    // Both outcomes occur: the test says something of what is accepted.
    eprintln!("{scenes} scenes, {errors} errors");
    assert!(
        scenes > 50 && errors > 5,
        "{scenes} scenes, {errors} errors"
    );
}
