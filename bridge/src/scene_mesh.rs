//! The cabling of a scene's mesh: which port of which T-Module reaches which, from the
//! winged-edge topology (two modules are cabled when they share a vertex and a face, as the
//! paper wires them).

use std::collections::BTreeMap;

use meshtwin::Topology as SceneTopology;
use meshtwin_firmware::host::MeshMap;
use meshtwin_firmware::packet::{ModuleKind, Neighbour, NeighbourTable, UART_PORTS};
use meshtwin_meshsim::topology::{ModuleSpec, PortLink, Topology, module_id};

/// The simulated mesh of a scene: module `e` is the scene's edge `e` (ID `module_id(e)`), its
/// port `k` cabled to its `k`-th wing edge (left previous, left next, right previous, right
/// next), and `relay` the module on USB.
pub fn mesh_of_scene(topology: &SceneTopology, relay: usize) -> Topology {
    let edges = topology.edges();
    let modules = edges
        .iter()
        .enumerate()
        .map(|(e, edge)| {
            let mut ports: [Option<PortLink>; UART_PORTS] = [None; UART_PORTS];
            for (k, wing) in edge.wings.iter().enumerate().take(UART_PORTS) {
                if let Some(w) = *wing {
                    // The far module's port is the one whose wing is this module.
                    if let Some(back) = edges[w].wings.iter().position(|x| *x == Some(e)) {
                        ports[k] = Some(PortLink {
                            module: w,
                            port: back as u8,
                        });
                    }
                }
            }
            ModuleSpec {
                id: module_id(e),
                kind: ModuleKind::Sensing,
                ports,
            }
        })
        .collect();
    Topology {
        modules,
        relay,
        edges: None,
    }
}

/// The map a clean enumeration of `mesh` finds: every module's neighbour table as its cables
/// say, breadth-first from the relay (modules no cable path reaches are left out).
pub fn map_of_mesh(mesh: &Topology) -> MeshMap {
    let tables: BTreeMap<u64, NeighbourTable> = mesh
        .modules
        .iter()
        .map(|m| {
            let ports = m.ports.map(|l| {
                l.and_then(|l| {
                    mesh.modules.get(l.module).map(|far| Neighbour {
                        id: far.id,
                        port: l.port,
                    })
                })
            });
            (m.id, NeighbourTable { ports })
        })
        .collect();
    let relay = mesh.modules.get(mesh.relay).map_or(0, |m| m.id);
    MeshMap::build(relay, &tables)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wall_is_cabled_symmetrically_and_connected() {
        let scene = meshtwin::generate::wall();
        let mesh = mesh_of_scene(scene.topology(), 0);
        mesh.validate().unwrap();
        assert_eq!(mesh.modules.len(), 54);
        for (i, m) in mesh.modules.iter().enumerate() {
            for (k, link) in m.ports.iter().enumerate() {
                if let Some(l) = link {
                    let back = mesh.modules[l.module].ports[l.port as usize].unwrap();
                    assert_eq!((back.module, back.port as usize), (i, k));
                }
            }
        }
        // Every module is reachable from the relay.
        let mut seen = [false; 54];
        let mut queue = vec![0usize];
        seen[0] = true;
        while let Some(i) = queue.pop() {
            for l in mesh.modules[i].ports.iter().flatten() {
                if !seen[l.module] {
                    seen[l.module] = true;
                    queue.push(l.module);
                }
            }
        }
        assert!(seen.iter().all(|&s| s));
    }
}
