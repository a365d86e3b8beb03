//! The fast full pipeline on a stream of frames, as a person sculpts: the last 5 % of a
//! scenario's shape (the bench's warm start, 95 % to 100 %) spread over K frames, each read
//! through the resistive ladders (2 mm cells, no noise) and solved by one reconstructor in
//! turn, as studio A solves the relay's frames (`docs/bench.md`, "A sculpting stream").
//!
//! `cargo run --release -p meshtwin-bench --example stream -- wall bench alcove`
//!
//! K = 1 is the bench's warm run (one jump of 5 %); `K=1,10,40,160` (the default) spreads it
//! over that many frames: at the relay's 60 frames a second, 160 frames are 2.7 s for some
//! 7 mm of band travel on a 15 cm bulge, 10 frames a sixth of a second. The band settings of
//! every frame come from the shape at its progress (`meshtwin_truth::settings_for_shape`,
//! the same function the ground truth uses), so the last frame is the ground truth's final
//! frame and its error is against the rod simulation (the bench's truth cache in the system's
//! temporary directory, `meshtwin-speed-cache/`, shared with `solver_speed`). Per K: how many
//! frames read the same as the one before (the reconstructor then returns its last answer,
//! `Reconstructor::solve`), the per-frame wall time (median, 90th percentile, largest) and
//! iterations, and the last frame's error. `RESOLVE=1` also solves the repeated frames (their
//! first reading nudged by picometres), to show what the reuse saves; `VERBOSE=1` prints each
//! solved frame (how many of its readings changed, iterations, ms) on stderr, with how far its vertices moved from the last answer. `EXACT=1` streams the
//! set extensions themselves instead of the ladders' cells (every frame changes a little);
//! `BOUNDARY=1` gives each band, from the frame its reading changed on, the boundary between
//! its old and new cells instead of the new cell's centre (what a stream knows of a band that
//! one frame does not).

mod common;

use std::time::Instant;

use meshtwin::{Frame, Options, Reconstructor, Variant};
use meshtwin_bench::run::vertex_error;
use meshtwin_bench::truth::{WARM_PROGRESS, frame_of, ground_truth_cached, truth_scene};
use meshtwin_truth::{LadderNoise, PhysicsOptions, read_sensors, settings_for_shape};

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// A frame with its first band reading moved by `i` picometres: the same readings, to the
/// solver a new frame (each repeat nudged by another amount, so that none repeats the last).
fn nudged(frame: &Frame, i: usize) -> Frame {
    let mut f = frame.clone();
    let first = f.edges.iter_mut().find_map(|r| match r {
        Some(meshtwin::Reading::Bands { outer, .. }) => Some(outer),
        _ => None,
    });
    let outer = first.expect("a frame with a band reading to nudge");
    outer[0] += 1e-12 * i as f64;
    assert_ne!(f.edges, frame.edges, "the nudge changed the frame");
    f
}

/// Each module's four band readings (outer a, outer b, inner a, inner b), `None` where it has
/// no reading with inner bands.
fn band_values(f: &Frame) -> Vec<Option<[f64; 4]>> {
    f.edges
        .iter()
        .map(|r| match r {
            Some(meshtwin::Reading::Bands {
                outer,
                inner: Some(inner),
            }) => Some([outer[0], outer[1], inner[0], inner[1]]),
            _ => None,
        })
        .collect()
}

/// Each band's reading from the frame it changed on: the boundary between its old and new
/// cells (where the band was when it changed, to within one frame's travel), kept until it
/// changes again; a band that has not changed keeps its cell's centre. A measurement of what
/// a stream knows that one frame does not, not an estimator: it ignores the travel since the
/// change.
fn boundary(frames: &[Frame]) -> Vec<Frame> {
    let mut est = band_values(&frames[0]);
    let mut out = vec![frames[0].clone()];
    for i in 1..frames.len() {
        let (prev, now) = (band_values(&frames[i - 1]), band_values(&frames[i]));
        let mut f = frames[i].clone();
        for e in 0..f.edges.len() {
            if let (Some(p), Some(n), Some(x)) = (prev[e], now[e], est[e].as_mut()) {
                for b in 0..4 {
                    if p[b] != n[b] {
                        x[b] = 0.5 * (p[b] + n[b]);
                    }
                }
                f.edges[e] = Some(meshtwin::Reading::Bands {
                    outer: [x[0], x[1]],
                    inner: Some([x[2], x[3]]),
                });
            }
        }
        out.push(f);
    }
    out
}

fn main() {
    common::trace_from_env();
    let names = common::names_or_wall();
    let ks: Vec<usize> = std::env::var("K")
        .unwrap_or_else(|_| "1,10,40,160".into())
        .split(',')
        .filter_map(|s| s.parse().ok())
        .filter(|&k| k > 0)
        .collect();
    let resolve = std::env::var("RESOLVE").is_ok_and(|v| v == "1");
    let verbose = std::env::var("VERBOSE").is_ok_and(|v| v == "1");
    let exact = std::env::var("EXACT").is_ok_and(|v| v == "1");
    let at_boundary = std::env::var("BOUNDARY").is_ok_and(|v| v == "1");
    let dir = std::env::temp_dir().join("meshtwin-speed-cache");
    println!(
        "| scenario | modules | frames K | repeated frames | solve | ms a frame: median / p90 / max | iterations a frame: mean / max | not converged | all K frames ms | last frame RMS / max mm |"
    );
    println!("| --- | ---: | ---: | ---: | --- | --- | --- | ---: | ---: | --- |");
    for name in &names {
        let sc = common::scenario(name);
        let (gt, source) =
            ground_truth_cached(&sc, &PhysicsOptions::default(), Some(&dir)).expect("ground truth");
        eprintln!(
            "{}: ground truth in {:.1} s ({source:?})",
            sc.name, gt.seconds
        );
        let ts = truth_scene(&sc.scene);
        let frame_at = |amount: f64, t: f64| {
            let settings = settings_for_shape(&ts, &sc.target(amount)).expect("band settings");
            let readings = read_sensors(&settings, &LadderNoise::default(), 7).expect("readings");
            frame_of(&readings, exact, t)
        };
        let options = Options {
            variant: Variant::Full,
            ..Options::default()
        };
        for &k in &ks {
            let frames: Vec<Frame> = (0..=k)
                .map(|i| {
                    let amount = WARM_PROGRESS + (1.0 - WARM_PROGRESS) * i as f64 / k as f64;
                    frame_at(amount, i as f64 / 60.0)
                })
                .collect();
            assert_eq!(
                &frames[k].edges,
                if exact {
                    &gt.state.exact.edges
                } else {
                    &gt.state.quantised.edges
                },
                "the last frame is the ground truth's"
            );
            let frames = if at_boundary {
                let b = boundary(&frames);
                // How far each band's last reading is from its set extension, both ways.
                let set = band_values(&gt.state.exact);
                let rms = |f: &Frame| {
                    let (mut sum, mut n) = (0.0, 0usize);
                    for (r, x) in band_values(f).iter().zip(&set) {
                        if let (Some(r), Some(x)) = (r, x) {
                            for (a, e) in r.iter().zip(x) {
                                sum += (a - e).powi(2);
                                n += 1;
                            }
                        }
                    }
                    (sum / n.max(1) as f64).sqrt() * 1e3
                };
                eprintln!(
                    "{name} K={k}: last frame's band readings {:.3} mm RMS from the set extensions (cell centres), {:.3} mm (boundaries where changed)",
                    rms(&frames[k]),
                    rms(&b[k])
                );
                b
            } else {
                frames
            };
            let repeated = (1..=k)
                .filter(|&i| frames[i].edges == frames[i - 1].edges)
                .count();
            for solve_all in [false, true] {
                if solve_all && (!resolve || repeated == 0) {
                    continue;
                }
                let mut r = Reconstructor::new(sc.scene.clone());
                let first = r.solve(&frames[0], &options).expect("first frame");
                assert!(first.converged, "{name}: the 95 % frame did not converge");
                let (mut ms, mut its, mut unconverged) = (Vec::new(), Vec::new(), 0);
                let mut last = first;
                let all = Instant::now();
                for i in 1..=k {
                    let frame = if solve_all && frames[i].edges == frames[i - 1].edges {
                        nudged(&frames[i], i)
                    } else {
                        frames[i].clone()
                    };
                    let started = Instant::now();
                    let g = r.solve(&frame, &options).expect("solve");
                    ms.push(started.elapsed().as_secs_f64() * 1e3);
                    if verbose && g.iterations > 0 {
                        let changed = (0..frame.edges.len())
                            .filter(|&e| frames[i].edges[e] != frames[i - 1].edges[e])
                            .count();
                        // Anchored vertices stay where the scene puts them: the largest
                        // move is the free vertices'.
                        let (_, moved) = vertex_error(&sc, &g.vertices, &last.vertices);
                        eprintln!(
                            "{name} K={k} frame {i}: {changed} readings changed, {} iterations, {:.2} ms, vertices moved up to {:.2} mm",
                            g.iterations,
                            ms.last().copied().unwrap_or_default(),
                            moved * 1e3
                        );
                    }
                    its.push(g.iterations as f64);
                    unconverged += usize::from(!g.converged);
                    last = g;
                }
                let total = all.elapsed().as_secs_f64() * 1e3;
                let g = last;
                let (rms, max) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                println!(
                    "| {name} | {} | {k} | {repeated} | {} | {:.2} / {:.2} / {:.2} | {:.1} / {} | {unconverged} | {total:.1} | {:.2} / {:.2} |",
                    sc.scene.edge_count(),
                    if solve_all {
                        "every frame"
                    } else {
                        "changed frames"
                    },
                    percentile(&ms, 0.5),
                    percentile(&ms, 0.9),
                    percentile(&ms, 1.0),
                    its.iter().sum::<f64>() / its.len() as f64,
                    its.iter().copied().fold(0.0, f64::max),
                    rms * 1e3,
                    max * 1e3,
                );
            }
        }
    }
}
