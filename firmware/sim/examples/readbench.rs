//! Full-read benchmark: the wall and a 1 000-module mesh, polling one module at a time (the
//! paper) against one sweep, next to the wire-time lower bound, on simulated 1 Mbaud links.
//!
//! `cargo run --release -p meshtwin-meshsim --example readbench`
//! (`-- --baud 115200` for another link rate, `--processing-us 5` for another per-frame
//! processing time than the default, the board binary's measured 51 us; all times are
//! simulated, not wall-clock).

use meshtwin_firmware::config::Settings;
use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::packet::{Message, Query, sweep_flags};
use meshtwin_meshsim::{MeshSim, SimConfig, SimHost, Topology};

struct Row {
    name: &'static str,
    modules: usize,
    relay_ports: usize,
    depth: usize,
    discover_ms: f64,
    enumerate_ms: f64,
    polled_ms: f64,
    sweep_ms: f64,
    sweep_max_ms: f64,
    complete: bool,
    bound_ms: f64,
    tree_bound_ms: f64,
    relay_bytes: u64,
    per_hop_us: f64,
    tx_dropped: u32,
}

fn fit_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = points.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    if sxx > 0.0 { sxy / sxx } else { 0.0 }
}

fn bench(
    name: &'static str,
    topo: Topology,
    baud: u32,
    processing_ns: u64,
    scan_period_us: u32,
) -> anyhow::Result<Row> {
    let settings = Settings {
        scan_period_us,
        ..Settings::default()
    };
    let config = SimConfig {
        baud,
        settings,
        processing_ns,
        ..SimConfig::default()
    };
    let n = topo.modules.len();
    let relay = topo.relay;
    let relay_ports = topo.degree(relay);
    let mut h = SimHost::new(MeshSim::new(topo, config)?, RequesterConfig::default());
    h.sim.set_band_source(Box::new(|i, _, t| {
        let e = 0.08 + 0.04 * ((i as f64) * 0.7 + t).sin();
        [e, e - 0.01, e + 0.01, e]
    }));
    h.sim.advance(20_000);
    // Budgets: eight times the time the records of all modules take over one link.
    let byte_us = 10e6 / baud as f64;
    let budget =
        |q: Query| (8.0 * n as f64 * q.record_len() as f64 * byte_us).max(200_000.0) as u32;
    let t0 = h.sim.now_us();
    let map = h
        .discover(budget(Query::Neighbours))
        .ok_or_else(|| anyhow::anyhow!("{name}: discovery failed"))?;
    let discover_ms = (h.sim.now_us() - t0) as f64 / 1000.0;
    anyhow::ensure!(
        map.modules.len() == n,
        "{name}: discovered {} of {n}",
        map.modules.len()
    );
    let depth = map.modules.values().map(|m| m.depth).max().unwrap_or(0);
    let t0 = h.sim.now_us();
    let (polled_map, failed) = h.enumerate_polled(1_000_000);
    let enumerate_ms = (h.sim.now_us() - t0) as f64 / 1000.0;
    anyhow::ensure!(
        failed.is_empty() && polled_map.modules.len() == n,
        "{name}: polled enumeration found {} of {n}",
        polled_map.modules.len()
    );

    // Polling, one module at a time, breadth-first order.
    let mut order: Vec<_> = map.modules.values().collect();
    order.sort_by_key(|m| m.depth);
    let t0 = h.sim.now_us();
    let mut points = Vec::new();
    for m in &order {
        let (_, rtt) = h
            .request(&m.route, Message::ReadLengths, 1_000_000)
            .ok_or_else(|| anyhow::anyhow!("{name}: no reply"))?;
        points.push((m.depth as f64, rtt as f64));
    }
    let polled_ms = (h.sim.now_us() - t0) as f64 / 1000.0;
    let per_hop_us = fit_slope(&points) / 2.0;

    // Sweeps.
    let into_relay = |h: &SimHost| -> u64 {
        let t = h.sim.topology();
        t.modules[t.relay]
            .ports
            .iter()
            .flatten()
            .map(|l| h.sim.link_stats(l.module, l.port).bytes)
            .sum()
    };
    let mut times = Vec::new();
    let mut complete = true;
    let mut relay_bytes = 0;
    for _ in 0..5 {
        let before = into_relay(&h);
        let b = budget(Query::Lengths);
        let s = h.sweep(Query::Lengths, b, 2_000, b as u64 + 1_000_000);
        relay_bytes = into_relay(&h) - before;
        complete &= s.last_flags == Some(sweep_flags::LAST) && s.records.len() == n;
        times.push(s.duration_us as f64 / 1000.0);
        h.sim.advance(1_000);
    }
    let sweep_ms = times.iter().sum::<f64>() / times.len() as f64;
    let tx_dropped: u32 = (0..n).map(|i| h.sim.module(i).stats().tx_dropped).sum();
    let sweep_max_ms = times.iter().cloned().fold(0.0, f64::max);

    // Wire-time lower bound: the records of every other module (ID + lengths = 23 bytes) must
    // cross the relay's UART ports, 10 bits per byte, at best split evenly over those ports.
    let rec = Query::Lengths.record_len() as f64;
    let byte_s = 10.0 / baud as f64;
    let bound_ms = (n - 1) as f64 * rec * byte_s / relay_ports as f64 * 1e3;
    // For the breadth-first tree actually used: the busiest relay port's subtree.
    let mut subtree = std::collections::BTreeMap::<u8, usize>::new();
    for m in map.modules.values() {
        if let Some(&p) = m.route.first() {
            *subtree.entry(p).or_default() += 1;
        }
    }
    let busiest = subtree.values().copied().max().unwrap_or(0);
    let tree_bound_ms = busiest as f64 * rec * byte_s * 1e3;
    Ok(Row {
        name,
        modules: n,
        relay_ports,
        depth,
        discover_ms,
        enumerate_ms,
        polled_ms,
        sweep_ms,
        sweep_max_ms,
        complete,
        bound_ms,
        tree_bound_ms,
        relay_bytes,
        per_hop_us,
        tx_dropped,
    })
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let baud = args
        .iter()
        .position(|a| a == "--baud")
        .and_then(|i| args.get(i + 1))
        .map(|b| b.parse())
        .transpose()?
        .unwrap_or(1_000_000u32);
    let processing_ns = match args.iter().position(|a| a == "--processing-us") {
        Some(i) => {
            let us: f64 = args
                .get(i + 1)
                .ok_or_else(|| anyhow::anyhow!("--processing-us needs a value"))?
                .parse()?;
            anyhow::ensure!(
                us.is_finite() && us >= 0.0,
                "--processing-us must be a non-negative number"
            );
            (us * 1000.0).round() as u64
        }
        None => SimConfig::default().processing_ns,
    };
    let started = std::time::Instant::now();
    // Sensing cadence does not change the traffic; a slower scan keeps the 1 000-module
    // simulation cheap.
    let wall = Topology::paper_wall();
    let rows = [
        bench("the paper's wall", wall.clone(), baud, processing_ns, 2_000)?,
        bench(
            "the paper's wall, interior relay",
            Topology {
                // Horizontal edge (3,2)-(3,3): four cabled ports.
                relay: wall
                    .grid_module((3, 2), (3, 3))
                    .expect("an interior module"),
                ..wall.clone()
            },
            baud,
            processing_ns,
            2_000,
        )?,
        bench(
            "wall 6x6 vertices (full grid)",
            Topology::wall(),
            baud,
            processing_ns,
            2_000,
        )?,
        bench(
            "mesh 15x35 vertices",
            Topology::thousand(),
            baud,
            processing_ns,
            50_000,
        )?,
    ];
    println!(
        "Full read of all band lengths at {baud} baud, {:.1} us processing per frame (simulated \
         time; 10 bits per byte)",
        processing_ns as f64 / 1000.0
    );
    println!(
        "| mesh | modules | relay ports | max hops | discovery: sweep ms / polled ms | polled read ms | polled Hz | sweep ms (max) | sweep Hz | complete | wire bound ms (even / BFS tree) | bytes into relay per sweep | per-hop latency us |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {:.1} / {:.1} | {:.1} | {:.2} | {:.2} ({:.2}) | {:.1} | {} | {:.2} / {:.2} | {} | {:.0} |",
            r.name,
            r.modules,
            r.relay_ports,
            r.depth,
            r.discover_ms,
            r.enumerate_ms,
            r.polled_ms,
            1e3 / r.polled_ms,
            r.sweep_ms,
            r.sweep_max_ms,
            1e3 / r.sweep_ms,
            r.complete,
            r.bound_ms,
            r.tree_bound_ms,
            r.relay_bytes,
            r.per_hop_us,
        );
    }
    // Where hubs would pay: the wire bound alone through a relay with k ports passes the 50 Hz
    // frame (20 ms) at N = 0.02 s * (baud / 10) * k / record bytes.
    let rec = Query::Lengths.record_len() as f64;
    for k in [2usize, 4] {
        let n = 0.02 * baud as f64 / 10.0 * k as f64 / rec + 1.0;
        println!(
            "50 Hz is out of reach for one relay with {k} cabled ports beyond about {n:.0} modules \
             ({rec} bytes per module, any routing): past that, hubs or more relays sharing the load pay."
        );
    }
    for r in &rows {
        println!(
            "{}: sweep at {:.0}% of the even-split wire bound; polling costs {:.1}x the sweep; \
             {} frames dropped on full output buffers.",
            r.name,
            100.0 * r.bound_ms / r.sweep_ms,
            r.polled_ms / r.sweep_ms,
            r.tx_dropped
        );
    }
    eprintln!("(simulated in {:.1} s)", started.elapsed().as_secs_f64());
    Ok(())
}
