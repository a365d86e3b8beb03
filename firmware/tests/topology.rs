//! The computer's map of the mesh from neighbour tables that do not fit together.

use std::collections::BTreeMap;

use meshtwin_firmware::host::{MapProblem, MeshMap};
use meshtwin_firmware::packet::{Neighbour, NeighbourTable};

/// One port's entry: (port, far module, far port).
type Entry = (u8, u64, u8);

/// Tables from per-module lists of entries.
fn tables(entries: &[(u64, &[Entry])]) -> BTreeMap<u64, NeighbourTable> {
    entries
        .iter()
        .map(|&(id, ports)| {
            let mut t = NeighbourTable::default();
            for &(p, far, far_port) in ports {
                t.ports[p as usize] = Some(Neighbour {
                    id: far,
                    port: far_port,
                });
            }
            (id, t)
        })
        .collect()
}

#[test]
fn consistent_tables_have_no_problems() {
    // 1 (relay) port 0 -- 2 port 1, 2 port 0 -- 3 port 2.
    let t = tables(&[
        (1, &[(0, 2, 1)]),
        (2, &[(1, 1, 0), (0, 3, 2)]),
        (3, &[(2, 2, 0)]),
    ]);
    let map = MeshMap::build(1, &t);
    assert_eq!(map.modules.len(), 3);
    assert_eq!(map.problems(&t), vec![]);
}

#[test]
fn contradicting_missing_and_unreached_tables_are_named() {
    let t = tables(&[
        // The relay says 2 is on its port 0, at 2's port 1; 2 says its port 1 holds 9.
        (1, &[(0, 2, 1), (1, 4, 0)]),
        (2, &[(1, 9, 3), (0, 3, 2)]),
        // 3 claims to be on 2's port 0 by its port 2, and it is: consistent.
        (3, &[(2, 2, 0)]),
        // 5 and 6 see each other but nobody reaches them.
        (5, &[(0, 6, 0)]),
        (6, &[(0, 5, 0)]),
    ]);
    let map = MeshMap::build(1, &t);
    let problems = map.problems(&t);
    assert_eq!(
        problems,
        vec![
            MapProblem::OneSided {
                near: (1, 0),
                far: (2, 1),
                far_says: Some(Neighbour { id: 9, port: 3 }),
            },
            // Module 4 is reached (the relay names it) but sent no table; 9 likewise (and
            // without its table, 2's claim about it can be neither confirmed nor refuted).
            MapProblem::NoTable { id: 4 },
            MapProblem::NoTable { id: 9 },
            MapProblem::Unreached { id: 5 },
            MapProblem::Unreached { id: 6 },
        ]
    );
    for p in &problems {
        assert!(!p.to_string().is_empty());
    }
    // No table from the relay: everything else is unreached, and that is said first.
    let mut no_relay = t.clone();
    no_relay.remove(&1);
    let map = MeshMap::build(1, &no_relay);
    assert_eq!(map.problems(&no_relay)[0], MapProblem::NoTable { id: 1 });
}
