//! Every decoder of outside bytes on mutated seed files (`support/mutate.rs` says how they are
//! mutated). What must hold of each decoder is in `support/decoders.rs`, shared with the
//! coverage-guided targets in `fuzz/` (nightly), which run the same checks for as long as one
//! likes.

#[path = "support/decoders.rs"]
mod checks;
#[path = "support/mutate.rs"]
mod mutate;

use meshtwin::inverse::MeshFormat;
use mutate::{Kind, edits, fuzz, mutated, of, reached};
use proptest::prelude::*;

macro_rules! seed {
    ($file:literal) => {
        include_bytes!(concat!("data/decoders/", $file)).as_slice()
    };
}

const MESHES: &[(&[u8], MeshFormat, Kind)] = &[
    (seed!("grid.obj"), MeshFormat::Obj, Kind::Text),
    (seed!("grid.stl"), MeshFormat::Stl, Kind::Binary),
    (seed!("grid.ascii.stl"), MeshFormat::Stl, Kind::Text),
    (seed!("grid.ascii.ply"), MeshFormat::Ply, Kind::Text),
    (seed!("grid.le.ply"), MeshFormat::Ply, Kind::Text),
    (seed!("grid.be.ply"), MeshFormat::Ply, Kind::Binary),
    (seed!("grid.glb"), MeshFormat::Glb, Kind::Json),
];

#[test]
fn the_seeds_are_accepted() {
    // Unmutated, every seed decodes: the mutations start from documents that reach the checks
    // past the decoders, not from ones refused at the first byte.
    for (bytes, format, _) in MESHES {
        meshtwin::inverse::TargetMesh::read(*bytes, *format, 1.0)
            .unwrap_or_else(|e| panic!("{format:?} seed: {e}"));
    }
    for (scene, frame, geometry) in [
        (
            checks::seed_scene(),
            seed!("grid.frame.json"),
            seed!("grid.geometry.json"),
        ),
        (
            checks::framed_scene(),
            seed!("framed.frame.json"),
            seed!("framed.geometry.json"),
        ),
    ] {
        meshtwin::Frame::read(frame)
            .and_then(|f| f.check(&scene))
            .expect("frame seed");
        meshtwin::Geometry::read(geometry)
            .and_then(|g| g.check_layout(&scene))
            .expect("geometry seed");
        assert!(
            checks::geometry_export(geometry, &scene),
            "geometry seed exports"
        );
        assert!(checks::frame(frame, &scene), "frame seed reconstructs");
    }
    meshtwin::export::Snapshot::read(seed!("grid.snapshot.json")).expect("snapshot seed");
    meshtwin::generate::read_obj_quads(seed!("quads.obj")).expect("quad seed");
}

#[test]
fn target_meshes() {
    let inputs = (0..MESHES.len(), 0u8..8)
        .prop_flat_map(|(which, pick)| (Just(which), Just(pick), edits(MESHES[which].2)))
        .prop_map(|(which, pick, e)| {
            let (seed, format, _) = MESHES[which];
            // Half the cases read the bytes as the seed's own format, half as any format.
            let format = if pick < 4 {
                format
            } else {
                checks::mesh_format(pick)
            };
            (mutated(seed, &e), format)
        });
    let n = fuzz(2048, inputs, |(bytes, format)| {
        checks::target_mesh(bytes, *format)
    });
    reached("target meshes", n, 2048, 4);
}

#[test]
fn scenes() {
    let n = fuzz(1024, of(checks::SEED_SCENE, Kind::Json), |b| {
        checks::scene(b)
    });
    reached("scenes", n, 1024, 4);
}

#[test]
fn snapshots() {
    let n = fuzz(1024, of(seed!("grid.snapshot.json"), Kind::Json), |b| {
        checks::snapshot(b)
    });
    reached("snapshots", n, 1024, 10);
}

#[test]
fn quad_meshes() {
    let n = fuzz(1024, of(seed!("quads.obj"), Kind::Text), |b| {
        checks::quad_obj(b)
    });
    reached("quad meshes", n, 1024, 1);
}

#[test]
fn geometries_and_their_exports() {
    let scenes = [checks::seed_scene(), checks::framed_scene()];
    let seeds = [seed!("grid.geometry.json"), seed!("framed.geometry.json")];
    let inputs = (0..2usize).prop_flat_map(move |k| (Just(k), of(seeds[k], Kind::Json)));
    let n = fuzz(1024, inputs, |(k, b)| {
        checks::geometry_export(b, &scenes[*k])
    });
    reached("geometries", n, 1024, 8);
}

#[test]
fn frames_and_their_reconstructions() {
    // Each accepted frame is reconstructed: fewer cases.
    let scenes = [checks::seed_scene(), checks::framed_scene()];
    let seeds = [seed!("grid.frame.json"), seed!("framed.frame.json")];
    let inputs = (0..2usize).prop_flat_map(move |k| (Just(k), of(seeds[k], Kind::Json)));
    let n = fuzz(256, inputs, |(k, b)| checks::frame(b, &scenes[*k]));
    reached("frames", n, 256, 5);
}
