//! What finding a scene from the cabling costs, and how well the layout holds the lengths:
//! `cargo run --release -p meshtwin-bridge --example discover_cost`. The paper's wall, a
//! cylinder, a grid of 15 x 35 faces framed on three sides and a 72 x 72 grid (10 224
//! modules), their members' lengths from each scene's start geometry; for each the time of
//! the topology alone and of the layout, the layout's length error, and the largest
//! distance of a laid-out vertex from the scene's after the best rigid motion (Kabsch).

use std::collections::BTreeMap;
use std::time::Instant;

use meshtwin::Scene;
use meshtwin::generate::{Grid, Sides, cylinder, wall};
use meshtwin::layout::LayoutOptions;
use meshtwin_bridge::{DiscoverOptions, End, discover, map_of_mesh, mesh_of_scene};
use nalgebra::{Matrix3, Vector3};

/// Largest distance between `b` moved rigidly onto `a` (best fit) and `a`, vertex `i` of `a`
/// being vertex `to[i]` of `b`.
fn fitted_distance(a: &[[f64; 3]], b: &[[f64; 3]], to: &[usize]) -> f64 {
    let n = a.len() as f64;
    let pa: Vec<Vector3<f64>> = a.iter().map(|p| Vector3::from(*p)).collect();
    let pb: Vec<Vector3<f64>> = to.iter().map(|&j| Vector3::from(b[j])).collect();
    let ca = pa.iter().sum::<Vector3<f64>>() / n;
    let cb = pb.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (x, y) in pa.iter().zip(&pb) {
        h += (y - cb) * (x - ca).transpose();
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    pa.iter()
        .zip(&pb)
        .map(|(x, y)| (r * (y - cb) + ca - x).norm())
        .fold(0.0, f64::max)
}

fn run(name: &str, scene: &Scene) {
    // The relay in the middle: every module within the protocol's longest route.
    let t = mesh_of_scene(scene.topology(), scene.edge_count() / 2);
    let map = map_of_mesh(&t);
    let edges = scene.topology().edges();
    let anchors = scene
        .anchors
        .iter()
        .filter_map(|&v| {
            let &e = scene.topology().vertex_edges(v).first()?;
            let end = if edges[e].vertices[0] == v {
                End::A
            } else {
                End::B
            };
            Some((t.modules[e].id, end))
        })
        .collect();
    let lengths: BTreeMap<u64, f64> = edges
        .iter()
        .enumerate()
        .map(|(e, edge)| {
            let [a, b] = edge.vertices.map(|v| Vector3::from(scene.vertices[v]));
            (t.modules[e].id, (a - b).norm())
        })
        .collect();
    let options = DiscoverOptions {
        anchors,
        lengths,
        module: scene.module.clone(),
        ..DiscoverOptions::default()
    };
    // The topology's part: a layout of one sweep, which does nearly nothing.
    let quick = DiscoverOptions {
        layout: LayoutOptions {
            max_steps: 1,
            pivots: 3,
            ..LayoutOptions::default()
        },
        ..options.clone()
    };
    let t0 = Instant::now();
    discover(&map, &quick).expect("discovery");
    let topology_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let found = discover(&map, &options).expect("discovery");
    let total_s = t0.elapsed().as_secs_f64();
    // Vertex i of the scene is the discovered vertex at the same module end.
    let theirs = found.scene.topology().edges();
    let index: BTreeMap<u64, usize> = found
        .ids
        .iter()
        .enumerate()
        .map(|(k, &id)| (id, k))
        .collect();
    let mut to = vec![usize::MAX; scene.vertices.len()];
    assert_eq!(
        found.ids.len(),
        edges.len(),
        "{name}: modules the map did not reach"
    );
    for (e, edge) in edges.iter().enumerate() {
        let k = index[&t.modules[e].id];
        to[edge.vertices[0]] = theirs[k].vertices[0];
        to[edge.vertices[1]] = theirs[k].vertices[1];
    }
    let with_modules: Vec<usize> = (0..to.len()).filter(|&v| to[v] != usize::MAX).collect();
    let a: Vec<[f64; 3]> = with_modules.iter().map(|&v| scene.vertices[v]).collect();
    let map_to: Vec<usize> = with_modules.iter().map(|&v| to[v]).collect();
    let off = fitted_distance(&a, &found.scene.vertices, &map_to);
    let l = &found.layout;
    println!(
        "| {name} | {} | {} | {:.3} | {:.3} | {} ({}) | {:.2e} / {:.2e} | {:.1} | {} |",
        edges.len(),
        found.scene.vertices.len(),
        topology_s * 1e3,
        total_s * 1e3,
        l.steps,
        if l.converged { "met" } else { "not met" },
        l.length_rms,
        l.length_max.0,
        off * 1e3,
        if l.flat { "flat" } else { "curved" },
    );
}

fn main() {
    println!(
        "| mesh | modules | vertices | topology ms | with layout ms | stress steps (tolerance) | member length error, RMS / largest (relative) | largest vertex distance after a rigid fit, mm | layout |"
    );
    println!("| --- | ---: | ---: | ---: | ---: | --- | --- | ---: | --- |");
    run("the paper's wall", &wall());
    run("cylinder, 3 rings of 8", &cylinder(3, 8, 0.4, 0.6).unwrap());
    let three = Sides {
        top: true,
        left: true,
        right: true,
        bottom: false,
    };
    let framed = Grid {
        frame_edges_are_rigid: true,
        ..Grid::new(16, 36, 0.3, three)
    };
    run(
        "15 x 35 grid framed on three sides",
        &framed.build().unwrap(),
    );
    run(
        "72 x 72 grid",
        &Grid::new(72, 72, 0.3, Sides::default()).build().unwrap(),
    );
}
