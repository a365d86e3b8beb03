//! What the bridge's integration tests share.

use meshtwin_meshsim::topology::{PortLink, Topology};

/// Module `i` installed the other way round: its port p is cabled where port p ^ 2 was.
pub fn reverse(t: &mut Topology, i: usize) {
    let old = t.modules[i].ports;
    for p in 0..4 {
        t.modules[i].ports[p] = old[p ^ 2];
        if let Some(l) = old[p ^ 2] {
            t.modules[l.module].ports[l.port as usize] = Some(PortLink {
                module: i,
                port: p as u8,
            });
        }
    }
    t.validate().unwrap();
}
