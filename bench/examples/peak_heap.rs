//! The peak heap of a cold reconstruction, per scenario, without the full bench: where the
//! memory of a large net goes (`docs/bench.md`, "Memory").
//!
//! `cargo run --release -p meshtwin-bench --example peak_heap -- wall net-1k net-10k`
//!
//! Each scenario's designed shape (its target surface, displaced by `measure`'s model) is
//! read as exact readings and reconstructed cold from a new reconstructor with a budget of
//! `ITERS` iterations a pass (default 1: every pattern, factorisation and buffer is allocated
//! by the first iteration, so the peak is the whole solve's). With `RUST_LOG=meshtwin=debug`
//! the heap held and its peak so far are printed at every debug event of the library (the
//! patterns, the factorisations' sizes, the passes).

mod common;

use std::time::Instant;

use meshtwin::measure::{displaced, measure};
use meshtwin::{Options, Reconstructor};
use meshtwin_bench::alloc::{self, CountingAlloc};
use tracing_subscriber::prelude::*;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

const MIB: f64 = 1024.0 * 1024.0;

/// Prints the heap beside every event it lets through.
struct HeapAtEvents;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for HeapAtEvents {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        struct Fields(String);
        impl tracing::field::Visit for Fields {
            fn record_debug(&mut self, f: &tracing::field::Field, v: &dyn std::fmt::Debug) {
                self.0.push_str(&format!(" {}={v:?}", f.name()));
            }
        }
        let mut fields = Fields(String::new());
        event.record(&mut fields);
        eprintln!(
            "heap {:8.1} MiB, peak {:8.1} MiB | {}{}",
            alloc::current() as f64 / MIB,
            alloc::peak_above(0).unwrap_or(0) as f64 / MIB,
            event.metadata().target(),
            fields.0
        );
    }
}

fn main() {
    tracing_subscriber::registry()
        .with(HeapAtEvents.with_filter(tracing_subscriber::EnvFilter::from_default_env()))
        .init();
    let iterations: usize = std::env::var("ITERS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    println!("| scenario | modules | iterations | s | peak MiB | held after MiB |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: |");
    for name in std::env::args().skip(1) {
        let sc = common::scenario(&name);
        let shape = displaced(&sc.scene, |p| sc.displacement(p, 1.0) * sc.falloff(p))
            .expect("designed shape");
        let frame = measure(&sc.scene, &shape).expect("readings");
        let base = alloc::current();
        alloc::reset_peak();
        let started = Instant::now();
        let mut r = Reconstructor::new(sc.scene.clone());
        let options = Options {
            max_iterations: iterations,
            ..Options::default()
        };
        let g = r.solve(&frame, &options).expect("solve");
        let seconds = started.elapsed().as_secs_f64();
        let peak = alloc::peak_above(base).unwrap_or(0) as f64 / MIB;
        let held = alloc::current().saturating_sub(base) as f64 / MIB;
        println!(
            "| {name} | {} | {} | {seconds:.2} | {peak:.1} | {held:.1} |",
            sc.scene.edge_count(),
            g.iterations
        );
    }
}
