//! What matching by cabling costs: `cargo run -p meshtwin-bridge --example match_cost
//! [--release]`. The wall and a 1 000-module grid, clean and with two plugs swapped, with and
//! without the relay's edge.

use std::time::Instant;

use meshtwin::Scene;
use meshtwin::generate::{Grid, Sides, wall};
use meshtwin_bridge::{MatchOptions, map_of_mesh, match_topology, mesh_of_scene};
use meshtwin_meshsim::topology::PortLink;

fn run(name: &str, scene: &Scene) {
    let mut t = mesh_of_scene(scene.topology(), 0);
    for (i, m) in t.modules.iter_mut().enumerate() {
        m.id = 0xABCD_0000_0000 ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    let clean = map_of_mesh(&t);
    // Two plugs of a module in the middle swapped.
    let m = t.modules.len() / 2;
    let ports: Vec<usize> = (0..4)
        .filter(|&p| t.modules[m].ports[p].is_some())
        .collect();
    let (a, b) = (ports[0], ports[1]);
    let (fa, fb) = (
        t.modules[m].ports[a].unwrap(),
        t.modules[m].ports[b].unwrap(),
    );
    t.modules[m].ports[a] = Some(fb);
    t.modules[m].ports[b] = Some(fa);
    t.modules[fb.module].ports[fb.port as usize] = Some(PortLink {
        module: m,
        port: a as u8,
    });
    t.modules[fa.module].ports[fa.port as usize] = Some(PortLink {
        module: m,
        port: b as u8,
    });
    let swapped = map_of_mesh(&t);
    for (what, map) in [("clean", &clean), ("two plugs swapped", &swapped)] {
        for relay_edge in [Some(0), None] {
            let t0 = Instant::now();
            let r = match_topology(
                map,
                scene,
                MatchOptions {
                    relay_edge,
                    ..MatchOptions::default()
                },
            );
            println!(
                "{name} ({} modules), {what}, relay edge {}: {:.3} s, {} of {} cable ends explained, {} mismatches",
                scene.edge_count(),
                if relay_edge.is_some() {
                    "given"
                } else {
                    "unknown"
                },
                t0.elapsed().as_secs_f64(),
                r.agreeing,
                r.cable_ends,
                r.mismatches.len()
            );
        }
    }
}

fn main() {
    run("wall", &wall());
    let mut g = Grid::new(15, 35, 0.3, Sides::WALL);
    g.frame_edges_are_rigid = true;
    run("15 x 35 grid", &g.build().expect("a valid grid"));
}
