//! What every decoder of outside bytes must hold, one function a decoder: no panic, and what is
//! accepted is whole (finite numbers, indices in range, a document that writes and reads back).
//! Each returns whether the bytes were accepted all the way to its last step.
//! `lib/tests/decoders.rs` runs them on mutated seed files in every test run; the cargo-fuzz
//! targets in `fuzz/` run the same functions under coverage guidance.

use meshtwin::export::{
    IgesOptions, Snapshot, validate_snapshot_name, write_glb, write_iges, write_obj, write_stl,
};
use meshtwin::generate::obj_scene;
use meshtwin::inverse::{MeshFormat, TargetMesh};
use meshtwin::surface::{SceneNet, Surface};
use meshtwin::{Frame, Geometry, ModuleParams, Options, Scene, Sensors, reconstruct};

/// The seed scene the frame and geometry checks hold documents against: a 3 x 3 grid of 12
/// T-Modules framed on three sides, with inner and outer bands.
pub const SEED_SCENE: &[u8] = include_bytes!("../data/decoders/grid.scene.json");

/// The same grid with its frame sides left out (the rigid frame between its anchors: top,
/// left and right), 6 T-Modules: the seed for documents over a framed scene.
pub const FRAMED_SCENE: &[u8] = include_bytes!("../data/decoders/framed.scene.json");

/// The seed scene, read.
pub fn seed_scene() -> Scene {
    Scene::read(SEED_SCENE).expect("the seed scene reads")
}

/// The framed seed scene, read.
pub fn framed_scene() -> Scene {
    Scene::read(FRAMED_SCENE).expect("the framed seed scene reads")
}

/// The target-mesh readers (the inverse's OBJ, STL, PLY and glTF binary): an accepted mesh has
/// a triangle, finite positions, indices in range, three distinct corners a triangle and a
/// finite area.
pub fn target_mesh(bytes: &[u8], format: MeshFormat) -> bool {
    let Ok(mesh) = TargetMesh::read(bytes, format, 1.0) else {
        return false;
    };
    assert!(
        !mesh.triangles.is_empty(),
        "an accepted mesh has a triangle"
    );
    assert!(
        mesh.positions.iter().flatten().all(|c| c.is_finite()),
        "an accepted mesh is finite"
    );
    for t in &mesh.triangles {
        assert!(
            t.iter().all(|&i| i < mesh.positions.len()),
            "index in range"
        );
        assert!(
            t[0] != t[1] && t[1] != t[2] && t[0] != t[2],
            "{t:?} repeats a corner"
        );
    }
    assert!(mesh.area().is_finite() && mesh.area() > 0.0);
    true
}

/// The format a fuzzer's first byte picks for [`target_mesh`].
pub fn mesh_format(pick: u8) -> MeshFormat {
    match pick % 4 {
        0 => MeshFormat::Obj,
        1 => MeshFormat::Stl,
        2 => MeshFormat::Ply,
        _ => MeshFormat::Glb,
    }
}

/// The scene reader (files, and the mirror's scene messages): an accepted scene writes, reads
/// back to the same vertices, anchors and edges, and its buildability check runs.
pub fn scene(bytes: &[u8]) -> bool {
    let Ok(scene) = Scene::read(bytes) else {
        return false;
    };
    let mut out = Vec::new();
    scene.write(&mut out).expect("an accepted scene writes");
    let again = Scene::read(out.as_slice()).expect("a written scene reads back");
    assert_eq!(again.vertices, scene.vertices);
    assert_eq!(again.anchors, scene.anchors);
    assert_eq!(
        again.topology().edge_vertices(),
        scene.topology().edge_vertices()
    );
    meshtwin::buildable::mesh_problems(&scene).expect("an accepted scene is valid");
    true
}

/// The frame reader and its check against `scene` (files, recordings, the mirror's frame
/// messages), then a reconstruction of a frame the check accepts: no non-finite number in
/// the geometry, which has the scene's layout.
pub fn frame(bytes: &[u8], scene: &Scene) -> bool {
    let Ok(frame) = Frame::read(bytes) else {
        return false;
    };
    if frame.check(scene).is_err() {
        return false;
    }
    let options = Options {
        max_iterations: 30,
        ..Options::default()
    };
    let Ok(g) = reconstruct(scene, &frame, &options) else {
        return false;
    };
    assert!(g.vertices.iter().flatten().all(|c| c.is_finite()));
    assert!(g.members.iter().flatten().flatten().all(|c| c.is_finite()));
    g.check_layout(scene)
        .expect("a reconstruction has the scene's layout");
    true
}

/// The geometry reader and its layout check (files, the mirror's geometry messages), then
/// every export `meshtwin export` makes of an accepted geometry over `scene`'s faces: member
/// splines, Coons patches and their tessellation, the OBJ, glTF, STL and IGES writers. A
/// tessellation that is returned is finite.
pub fn geometry_export(bytes: &[u8], scene: &Scene) -> bool {
    let Ok(g) = Geometry::read(bytes) else {
        return false;
    };
    if g.check_layout(scene).is_err() {
        return false;
    }
    // As `meshtwin export` builds it: the frame sides straight between their anchors. A
    // geometry whose member ends left their vertices is refused there.
    let net = match SceneNet::new(scene, &g) {
        Ok(net) => net,
        Err(e) => {
            assert!(g.check_member_ends(scene).is_err(), "{e}");
            return false;
        }
    };
    let Ok(surface) = Surface::build(&net.net()) else {
        return false;
    };
    let mesh = surface.tessellate(3).ok();
    let _ = write_obj(Vec::new(), &g.members, mesh.as_ref());
    let _ = write_glb(Vec::new(), &g.members, mesh.as_ref());
    if let Some(m) = &mesh {
        assert!(
            m.positions
                .iter()
                .chain(&m.normals)
                .flatten()
                .all(|c| c.is_finite())
        );
        let _ = write_stl(Vec::new(), m);
    }
    let curves = surface.member_bsplines();
    if let Ok(patches) = surface.patch_bsplines() {
        let whole = surface.net_bspline().ok();
        let whole = whole.as_ref().and_then(|n| n.surface());
        let _ = write_iges(
            Vec::new(),
            &curves,
            &patches,
            whole,
            &IgesOptions::default(),
        );
    }
    true
}

/// The snapshot reader: an accepted snapshot has a valid name, a time that parses, and writes.
pub fn snapshot(bytes: &[u8]) -> bool {
    let Ok(s) = Snapshot::read(bytes) else {
        return false;
    };
    validate_snapshot_name(&s.name).expect("an accepted snapshot's name is valid");
    s.saved_time().expect("an accepted snapshot's time parses");
    s.write(Vec::new()).expect("an accepted snapshot writes");
    true
}

/// `generate obj`'s quad-mesh reader and scene builder: an accepted scene writes and reads back.
pub fn quad_obj(bytes: &[u8]) -> bool {
    let Ok(scene) = obj_scene(
        bytes,
        1.0,
        vec![0, 1],
        Sensors::OuterInner,
        ModuleParams::default(),
    ) else {
        return false;
    };
    let mut out = Vec::new();
    scene.write(&mut out).expect("an accepted scene writes");
    Scene::read(out.as_slice()).expect("a generated scene reads back");
    meshtwin::buildable::mesh_problems(&scene).expect("an accepted scene is valid");
    true
}
