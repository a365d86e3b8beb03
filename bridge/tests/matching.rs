//! Matching an enumerated mesh to a scene by the structure of its cabling alone: several scene
//! shapes, symmetric ones reported as ambiguous, and deliberately mis-cabled meshes.

use std::collections::BTreeSet;

use meshtwin::generate::{Grid, Sides, cylinder, obj_scene, wall};
use meshtwin::{ModuleParams, Scene, Sensors};
use meshtwin_bridge::{
    MatchOptions, Mismatch, check_cabling_with_ids, map_of_mesh, match_topology, mesh_of_scene,
};
use meshtwin_firmware::packet::ModuleKind;
mod support;
use support::{l_shape, reverse};

use meshtwin_meshsim::topology::{ModuleSpec, PortLink, Topology};

/// New IDs, as a mesh of fresh modules would have (no ID map knows them).
fn relabel(t: &mut Topology, seed: u64) {
    let mut x = seed | 1;
    for m in &mut t.modules {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        m.id = x;
    }
}

/// The scene's mesh with new IDs and every third module reversed; returns the expected
/// module ID and direction of each edge.
fn fresh_mesh(scene: &Scene, relay: usize, seed: u64) -> (Topology, Vec<u64>, Vec<bool>) {
    let mut t = mesh_of_scene(scene.topology(), relay);
    relabel(&mut t, seed);
    let mut reversed = vec![false; t.modules.len()];
    for i in (1..t.modules.len()).step_by(3) {
        reverse(&mut t, i);
        reversed[i] = true;
    }
    let ids = t.modules.iter().map(|m| m.id).collect();
    (t, ids, reversed)
}

fn square_grid(n: usize) -> Scene {
    Grid::new(n, n, 0.3, Sides::ALL).build().unwrap()
}

/// A cube: every vertex of valence 3, 24 rotations.
fn cube() -> Scene {
    let obj = "\
v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n\
f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";
    obj_scene(
        obj.as_bytes(),
        1.0,
        vec![0],
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .unwrap()
}

fn assert_exact(scene: &Scene, relay: usize, options: MatchOptions, what: &str) {
    let (t, ids, reversed) = fresh_mesh(scene, relay, 0x5EED + relay as u64);
    let m = match_topology(&map_of_mesh(&t), scene, options);
    assert!(m.is_exact(), "{what}: {:?}", m.mismatches);
    assert_eq!(m.agreeing, m.cable_ends, "{what}");
    let got: Vec<u64> = m.assignment.ids.iter().map(|id| id.unwrap()).collect();
    assert_eq!(got, ids, "{what}: wrong modules");
    assert_eq!(m.assignment.reversed, reversed, "{what}: wrong directions");
}

fn alternatives(scene: &Scene, relay: usize, options: MatchOptions) -> usize {
    let (t, ids, _) = fresh_mesh(scene, relay, 77);
    let m = match_topology(&map_of_mesh(&t), scene, options);
    // Whatever it picked explains every cable.
    assert_eq!(m.agreeing, m.cable_ends);
    assert!(m.assignment.ids.iter().all(|id| id.is_some()));
    let picked: BTreeSet<u64> = m.assignment.ids.iter().flatten().copied().collect();
    assert_eq!(picked, ids.into_iter().collect());
    match m.mismatches.as_slice() {
        [] => 0,
        [
            Mismatch::Ambiguous {
                alternatives,
                edges,
            },
        ] => {
            assert!(!edges.is_empty());
            assert!(m.mismatches[0].to_string().contains("ambiguous"));
            *alternatives
        }
        other => panic!("unexpected mismatches {other:?}"),
    }
}

#[test]
fn asymmetric_nets_match_exactly_from_the_cabling_alone() {
    // The wall: framed on three sides, its one mirror symmetry is not a rotation.
    let w = wall();
    assert_exact(&w, 0, MatchOptions::default(), "wall, relay 0");
    assert_exact(&w, 30, MatchOptions::default(), "wall, relay 30");
    assert_exact(&l_shape(1.0), 2, MatchOptions::default(), "L shape");
    // Irregular and open: no seed beyond the relay's edge is needed either.
    let relay = MatchOptions {
        relay_edge: Some(5),
        ..MatchOptions::default()
    };
    assert_exact(&l_shape(1.0), 5, relay, "L shape, relay edge given");
}

#[test]
fn symmetric_nets_are_reported_ambiguous_until_the_relay_edge_breaks_the_symmetry() {
    let g = square_grid(4);
    // A square grid has four rotations; the relay alone could be on any of four edges.
    assert_eq!(alternatives(&g, 0, MatchOptions::default()), 3);
    let pinned = MatchOptions {
        relay_edge: Some(0),
        ..MatchOptions::default()
    };
    assert_eq!(alternatives(&g, 0, pinned), 0);
    assert_exact(&g, 0, pinned, "square grid, relay edge given");

    // A cylinder of 3 rings of 8: 8 rotations about its axis, and the half turn that
    // swaps its ends.
    let c = cylinder(3, 8, 0.5, 0.3).unwrap();
    assert_eq!(alternatives(&c, 0, MatchOptions::default()), 15);
    let c_edges = c.topology().edges();
    let on_ring = |e: usize, z: f64| {
        c_edges[e]
            .vertices
            .iter()
            .all(|&v| (c.vertices[v][2] - z).abs() < 1e-9)
    };
    // The relay on the middle ring: the half turn through its midpoint keeps its edge
    // (reversed), so even the relay's edge leaves one alternative, and it says so.
    let middle = (0..c.edge_count()).find(|&e| on_ring(e, 0.3)).unwrap();
    let pinned = MatchOptions {
        relay_edge: Some(middle),
        ..MatchOptions::default()
    };
    assert_eq!(alternatives(&c, middle, pinned), 1);
    // On the bottom ring nothing is left.
    let bottom = (0..c.edge_count()).find(|&e| on_ring(e, 0.0)).unwrap();
    let pinned = MatchOptions {
        relay_edge: Some(bottom),
        ..MatchOptions::default()
    };
    assert_exact(&c, bottom, pinned, "cylinder, relay on the bottom ring");

    // A cube: 24 rotations, 12 edges in two directions each.
    let k = cube();
    assert_eq!(alternatives(&k, 0, MatchOptions::default()), 23);
    let pinned = MatchOptions {
        relay_edge: Some(0),
        ..MatchOptions::default()
    };
    assert_eq!(alternatives(&k, 0, pinned), 1);
}

/// The mesh of the wall with fresh IDs, and its clean match.
fn wall_mesh() -> (Scene, Topology, Vec<u64>) {
    let w = wall();
    let (t, ids, _) = fresh_mesh(&w, 0, 99);
    (w, t, ids)
}

fn wrong_ends(m: &[Mismatch]) -> BTreeSet<(u64, u8)> {
    m.iter()
        .filter_map(|m| match m {
            Mismatch::WrongCable { at, .. } => Some(*at),
            _ => None,
        })
        .collect()
}

/// Exchanges the far ends of ports a and b, as MeshSim::swap_cables does.
fn swap(t: &mut Topology, a: (usize, u8), b: (usize, u8)) -> [(u64, u8); 4] {
    let fa = t.modules[a.0].ports[a.1 as usize].unwrap();
    let fb = t.modules[b.0].ports[b.1 as usize].unwrap();
    t.modules[a.0].ports[a.1 as usize] = Some(fb);
    t.modules[b.0].ports[b.1 as usize] = Some(fa);
    t.modules[fb.module].ports[fb.port as usize] = Some(PortLink {
        module: a.0,
        port: a.1,
    });
    t.modules[fa.module].ports[fa.port as usize] = Some(PortLink {
        module: b.0,
        port: b.1,
    });
    t.validate().unwrap();
    let id = |i: usize| t.modules[i].id;
    [
        (id(a.0), a.1),
        (id(b.0), b.1),
        (id(fa.module), fa.port),
        (id(fb.module), fb.port),
    ]
}

fn cabled(t: &Topology, i: usize) -> Vec<u8> {
    (0..4u8)
        .filter(|&p| t.modules[i].ports[p as usize].is_some())
        .collect()
}

#[test]
fn swapped_plugs_are_outvoted_and_named_port_by_port() {
    let (w, mut t, ids) = wall_mesh();
    // Two plugs of one interior module swapped.
    let m = (1..t.modules.len()).find(|&i| t.degree(i) == 4).unwrap();
    let ends = swap(&mut t, (m, 0), (m, 1));
    let r = match_topology(&map_of_mesh(&t), &w, MatchOptions::default());
    let got: Vec<u64> = r.assignment.ids.iter().map(|id| id.unwrap()).collect();
    assert_eq!(got, ids, "the swap moved modules");
    assert_eq!(wrong_ends(&r.mismatches), ends.into_iter().collect());
    assert_eq!(r.mismatches.len(), 4, "{:?}", r.mismatches);
    assert_eq!(r.cable_ends - r.agreeing, 4);
    let text = r.mismatches[0].to_string();
    assert!(text.starts_with("wrong cabling at module"), "{text}");
    assert!(text.contains("the scene puts edge"), "{text}");

    // Two cables of different modules far apart exchanged.
    let (w, mut t, ids) = wall_mesh();
    let a = (5..t.modules.len()).find(|&i| t.degree(i) >= 3).unwrap();
    let b = (a + 20..t.modules.len())
        .find(|&i| t.degree(i) >= 3)
        .unwrap();
    let (pa, pb) = (cabled(&t, a)[0], cabled(&t, b)[0]);
    let ends = swap(&mut t, (a, pa), (b, pb));
    let r = match_topology(&map_of_mesh(&t), &w, MatchOptions::default());
    let got: Vec<u64> = r.assignment.ids.iter().map(|id| id.unwrap()).collect();
    assert_eq!(got, ids);
    assert_eq!(wrong_ends(&r.mismatches), ends.into_iter().collect());
    // With the ID map known, the same four ends.
    let (_, m) = check_cabling_with_ids(&ids, &map_of_mesh(&t), &w);
    assert_eq!(wrong_ends(&m), ends.into_iter().collect());
    assert_eq!(m.len(), 4);
}

#[test]
fn missing_extra_and_unplugged_modules_are_named() {
    // A module that is not there: its neighbours' ports toward it are empty.
    let (w, mut t, ids) = wall_mesh();
    let gone = 20;
    for (p, l) in t.modules[gone].ports.into_iter().enumerate() {
        if let Some(l) = l {
            t.modules[l.module].ports[l.port as usize] = None;
            t.modules[gone].ports[p] = None;
        }
    }
    let r = match_topology(&map_of_mesh(&t), &w, MatchOptions::default());
    assert_eq!(r.mismatches, vec![Mismatch::NoModule { edge: gone }]);
    assert_eq!(r.assignment.ids[gone], None);
    assert_eq!(r.assignment.ids[gone + 1], Some(ids[gone + 1]));
    assert!(r.mismatches[0].to_string().contains("scene edge 20"));

    // A module more than the scene has, on a free port of a perimeter module.
    let (w, mut t, _) = wall_mesh();
    let host = (1..t.modules.len()).find(|&i| t.degree(i) < 4).unwrap();
    let free = (0..4u8)
        .find(|&p| t.modules[host].ports[p as usize].is_none())
        .unwrap();
    let extra_id = 0xE77A;
    t.modules.push(ModuleSpec {
        id: extra_id,
        kind: ModuleKind::Sensing,
        ports: [
            Some(PortLink {
                module: host,
                port: free,
            }),
            None,
            None,
            None,
        ],
    });
    let new = t.modules.len() - 1;
    t.modules[host].ports[free as usize] = Some(PortLink {
        module: new,
        port: 0,
    });
    t.validate().unwrap();
    let r = match_topology(&map_of_mesh(&t), &w, MatchOptions::default());
    assert!(
        r.mismatches
            .contains(&Mismatch::NotInScene { id: extra_id })
    );
    let host_id = t.modules[host].id;
    assert_eq!(wrong_ends(&r.mismatches), [(host_id, free)].into());
    assert!(r.mismatches.iter().any(|m| matches!(
        m,
        Mismatch::WrongCable {
            expected: None,
            far: (id, 0, None),
            ..
        } if *id == extra_id
    )));
    assert_eq!(r.mismatches.len(), 2, "{:?}", r.mismatches);

    // One cable pulled at both ends: two missing cables, each naming what belongs there.
    let (w, mut t, _) = wall_mesh();
    let i = (1..t.modules.len()).find(|&i| t.degree(i) == 4).unwrap();
    let l = t.modules[i].ports[2].unwrap();
    t.modules[i].ports[2] = None;
    t.modules[l.module].ports[l.port as usize] = None;
    let r = match_topology(&map_of_mesh(&t), &w, MatchOptions::default());
    let missing: BTreeSet<(u64, u8)> = r
        .mismatches
        .iter()
        .map(|m| match m {
            Mismatch::MissingCable { at, .. } => *at,
            other => panic!("unexpected {other}"),
        })
        .collect();
    let id = |k: usize| t.modules[k].id;
    assert_eq!(missing, [(id(i), 2), (id(l.module), l.port)].into());
    assert!(
        r.mismatches[0]
            .to_string()
            .starts_with("missing cable at module")
    );
}

#[test]
fn an_empty_or_foreign_mesh_reports_instead_of_guessing() {
    let w = wall();
    let empty = meshtwin_firmware::host::MeshMap::default();
    let r = match_topology(&empty, &w, MatchOptions::default());
    assert_eq!(
        r.mismatches
            .iter()
            .filter(|m| matches!(m, Mismatch::NoModule { .. }))
            .count(),
        54
    );
    // A relay edge out of range finds nothing to seed from.
    let (t, _, _) = fresh_mesh(&w, 0, 3);
    let r = match_topology(
        &map_of_mesh(&t),
        &w,
        MatchOptions {
            relay_edge: Some(999),
            ..MatchOptions::default()
        },
    );
    assert!(r.assignment.ids.iter().all(|id| id.is_none()));
    assert_eq!(r.agreeing, 0);
}

#[test]
fn any_swapped_pair_of_plugs_is_found_on_the_wall_and_the_cylinder() {
    let c = cylinder(4, 6, 0.5, 0.3).unwrap();
    let cases = [(wall(), None), (c, Some(0))];
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = |n: usize| {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % n as u64) as usize
    };
    let mut tried = 0;
    let (mut missed, mut worse) = (0, 0);
    for (scene, relay_edge) in &cases {
        let options = MatchOptions {
            relay_edge: *relay_edge,
            ..MatchOptions::default()
        };
        for _ in 0..40 {
            let (mut t, ids, reversed) = fresh_mesh(scene, 0, 11);
            let n = t.modules.len();
            let a = next(n);
            let b = next(n);
            let (ca, cb) = (cabled(&t, a), cabled(&t, b));
            let (pa, pb) = (ca[next(ca.len())], cb[next(cb.len())]);
            // Skip a no-op (the two ports on one cable, or one port twice).
            let fa = t.modules[a].ports[pa as usize].unwrap();
            if (a, pa) == (b, pb) || (fa.module, fa.port) == (b, pb) {
                continue;
            }
            let ends = swap(&mut t, (a, pa), (b, pb));
            // A swap that cuts the mesh in two leaves part of it unreachable: not this test.
            if map_of_mesh(&t).modules.len() < n {
                continue;
            }
            tried += 1;
            let r = match_topology(&map_of_mesh(&t), scene, options);
            let got: Vec<u64> = r.assignment.ids.iter().map(|id| id.unwrap_or(0)).collect();
            let exact = got == ids
                && r.assignment.reversed == reversed
                && wrong_ends(&r.mismatches) == ends.into_iter().collect()
                && r.mismatches.len() == 4;
            // The truth explains all but the four moved ends; another answer can explain as
            // many or more (a module on one cable, swapped, fits elsewhere as well).
            if !exact {
                eprintln!(
                    "swap {a}:{pa} with {b}:{pb}: {} of {} ends explained, the truth {}",
                    r.agreeing,
                    r.cable_ends,
                    r.cable_ends - 4
                );
                missed += 1;
                if r.agreeing < r.cable_ends - 4 {
                    worse += 1;
                }
            }
        }
    }
    assert!(tried > 60);
    println!("{tried} swaps: {missed} not the truth, {worse} explained worse than the truth");
    // Measured: 79 swaps, 5 not the truth, 1 worse (docs/bridge.md).
    assert!(missed * 10 <= tried, "{missed} of {tried} not the truth");
    assert!(
        worse * 40 <= tried,
        "{worse} of {tried} worse than the truth"
    );
}
