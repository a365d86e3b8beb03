//! What the bridge's integration tests share.

use meshtwin::generate::obj_scene;
use meshtwin::{ModuleParams, Scene, Sensors};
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

/// An L of three quads around a corner, plus a fourth hanging off one arm, written as an OBJ
/// file with unit sides and scaled by `side` metres: no symmetry at all.
pub fn l_shape(side: f64) -> Scene {
    let obj = "\
v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nv 0 1 0\nv 1 1 0\nv 2 1 0\nv 3 1 0\nv 0 2 0\nv 1 2 0\n\
f 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 5 6 10 9\n";
    obj_scene(
        obj.as_bytes(),
        side,
        vec![0, 1],
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .unwrap()
}
