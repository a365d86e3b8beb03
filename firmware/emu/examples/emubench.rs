//! Figures of the board binary in the rp2040js emulator, for chains of N modules (relay first,
//! module i's UART1 to module i+1's UART0, 1 Mbaud): time until the relay's USB CDC is
//! configured, polled enumeration, a routed lengths read of the farthest module, and back-to-back
//! lengths sweeps (records per second of emulated time), with the emulator's speed; and the
//! same figures from the discrete-event simulator (`meshtwin-meshsim`, default settings) for
//! the same chain, to compare its timing model with the real binary.
//!
//! ```sh
//! cargo run --release -p meshtwin-fwemu --example emubench [-- [--profile] 2 4 8]
//! ```
//!
//! Per-hop delays come from a byte trace of the links (the harness's `trace`) during the far
//! read and one extra sweep: at each module between relay and target, from the end of the
//! frame it received (the delimiter's stop bit) to the start of the first byte it sent on.
//!
//! `--profile` samples the program counter of module 1 during the sweeps of each chain and
//! prints the functions where it spends its time (symbolised with `llvm-symbolizer` from the
//! ELF's symbols, if that tool is on the path).

use std::time::Instant;

use anyhow::{Context, bail};
use meshtwin_firmware::Packet;
use meshtwin_firmware::decode_frame;
use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::packet::ModuleKind;
use meshtwin_firmware::packet::{Message, Query, sweep_flags};
use meshtwin_fwemu::{EmuHost, Harness, ModuleSpec, WireFrame, locate, probe_counts, split_frames};
use meshtwin_meshsim::topology::{ModuleSpec as SimModule, PortLink, module_id};
use meshtwin_meshsim::{MeshSim, SimConfig, SimHost, Topology};

/// The simulator's figures for the chain: (enumeration ms, far RTT us, sweep ms).
fn simulated(n: usize) -> anyhow::Result<(f64, u64, f64)> {
    let modules = (0..n)
        .map(|i| SimModule {
            id: module_id(i),
            kind: ModuleKind::Sensing,
            ports: [
                (i > 0).then(|| PortLink {
                    module: i - 1,
                    port: 1,
                }),
                (i + 1 < n).then(|| PortLink {
                    module: i + 1,
                    port: 0,
                }),
                None,
                None,
            ],
        })
        .collect();
    let topo = Topology {
        modules,
        relay: 0,
        edges: None,
    };
    let mut host = SimHost::new(
        MeshSim::new(topo, SimConfig::default())?,
        RequesterConfig::default(),
    );
    host.sim.advance(20_000);
    let t0 = host.sim.now_us();
    let (map, failed) = host.enumerate_polled(500_000);
    if map.modules.len() != n || !failed.is_empty() {
        bail!("simulator enumerated {} of {n}", map.modules.len());
    }
    let enum_ms = (host.sim.now_us() - t0) as f64 / 1e3;
    let (_, rtt) = host
        .request(&vec![1u8; n - 1], Message::ReadLengths, 500_000)
        .context("simulated far read")?;
    let sweeps = 20;
    let t0 = host.sim.now_us();
    for _ in 0..sweeps {
        let s = host.sweep(Query::Lengths, 50_000, 2_000, 200_000);
        if s.last_flags.is_none() || s.records.len() != n {
            bail!("simulated sweep incomplete");
        }
    }
    let sweep_ms = (host.sim.now_us() - t0) as f64 / 1e3 / sweeps as f64;
    Ok((enum_ms, rtt, sweep_ms))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let profile = args.iter().any(|a| a == "--profile");
    let sizes: Vec<usize> = args
        .iter()
        .filter(|a| *a != "--profile")
        .map(|a| a.parse().context("module counts are integers"))
        .collect::<anyhow::Result<_>>()?;
    let sizes = if sizes.is_empty() {
        vec![2, 4, 8]
    } else {
        sizes
    };
    let tc = locate()?;
    println!("firmware: {}", tc.firmware.display());
    println!(
        "{:>3} {:>9} {:>11} {:>12} {:>10} {:>12} {:>13} {:>12} {:>10}",
        "N",
        "usb_ms",
        "enum_ms",
        "far_rtt_us",
        "sweep_ms",
        "sweeps_per_s",
        "records_per_s",
        "emu_Minstr/s",
        "slowdown"
    );
    for &n in &sizes {
        if n == 0 {
            bail!("a mesh needs at least one module");
        }
        let modules: Vec<ModuleSpec> = (0..n)
            .map(|i| ModuleSpec {
                id: 0xbe9c_0000 + i as u64,
                actuated: false,
                relay: i == 0,
            })
            .collect();
        let links: Vec<_> = (0..n - 1).map(|i| ((i, 1u8), (i + 1, 0u8))).collect();
        let wall = Instant::now();
        let mut h = Harness::spawn(&tc, &modules, &links)?;
        for i in 0..n {
            let counts =
                core::array::from_fn(|b| probe_counts(Some(20_000 + 4_000 * (i + b) as i32)));
            h.set_adc(i, counts)?;
        }
        if !h.wait_usb(200_000)? {
            bail!("USB CDC not configured in 200 ms");
        }
        let usb_us = h.now_us();
        // Let every link learn its neighbours and the scans settle.
        h.run(10_000, &[], false)?;
        let mut host = EmuHost::new(h, RequesterConfig::default());

        let t0 = host.harness.now_us();
        let (map, failed) = host.enumerate_polled(500_000)?;
        let enum_us = host.harness.now_us() - t0;
        if map.modules.len() != n || !failed.is_empty() {
            bail!(
                "enumerated {} of {n} modules, failed {failed:?}",
                map.modules.len()
            );
        }
        let far = vec![1u8; n - 1];
        // Per-hop delays: five traced far reads and sweeps (the delays depend on where in its
        // main loop a module is when a frame ends); the first of them also profiled.
        let timeline = profile && n > 2;
        let mut routed = Delays::default();
        let mut sweep = Delays::default();
        let mut hop_samples = Vec::new();
        let mut rtt = 0;
        for round in 0..5 {
            if timeline && round == 0 {
                host.harness.timeline_start(1)?;
            }
            host.harness.trace(true)?;
            let (_, t) = host
                .request(&far, Message::ReadLengths, 500_000)?
                .context("farthest module did not answer")?;
            if round == 0 {
                rtt = t;
            }
            let (bytes, byte_ns) = host.harness.trace(true)?;
            let r = hop_delays(&split_frames(&bytes, byte_ns), n, Kind::Routed);
            let s = host.sweep(Query::Lengths, 50_000, 2_000, 200_000)?;
            if s.records.len() != n {
                bail!("traced sweep incomplete: {} records", s.records.len());
            }
            let (bytes, byte_ns) = host.harness.trace(false)?;
            let w = hop_delays(&split_frames(&bytes, byte_ns), n, Kind::Sweep);
            if timeline && round == 0 {
                let windows: Vec<(u64, u64)> = r
                    .windows
                    .iter()
                    .chain(&w.windows)
                    .filter(|w| w.0 == 1)
                    .map(|w| (w.1, w.2))
                    .collect();
                hop_samples = host.harness.timeline_stop(1, &windows)?;
            }
            routed.extend(r);
            sweep.extend(w);
            host.harness.run(1_000, &[], false)?;
        }
        let all: Vec<f64> = [&routed.down, &routed.up, &sweep.down, &sweep.up]
            .into_iter()
            .flatten()
            .copied()
            .collect();

        let sweeps = 20;
        let sampled = profile && n > 1;
        if sampled {
            host.harness.profile(1, 7)?;
        }
        let t0 = host.harness.now_us();
        let mut records = 0;
        for _ in 0..sweeps {
            let s = host.sweep(Query::Lengths, 50_000, 2_000, 200_000)?;
            let flags = s.last_flags.context("sweep timed out")?;
            if flags & sweep_flags::INCOMPLETE != 0 || s.records.len() != n {
                bail!(
                    "incomplete sweep: {} records, flags {flags:#x}",
                    s.records.len()
                );
            }
            records += s.records.len();
        }
        let sweep_us = (host.harness.now_us() - t0) as f64;
        let samples = if sampled {
            host.harness.profile(1, 0)?
        } else {
            Vec::new()
        };
        let stats = host.harness.stats()?;
        let emu_s = stats.now_us / 1e6;
        let wall_s = wall.elapsed().as_secs_f64();
        println!(
            "{:>3} {:>9.1} {:>11.2} {:>12} {:>10.3} {:>12.0} {:>13.0} {:>12.1} {:>9.0}x",
            n,
            usb_us as f64 / 1e3,
            enum_us as f64 / 1e3,
            rtt,
            sweep_us / sweeps as f64 / 1e3,
            sweeps as f64 / (sweep_us / 1e6),
            records as f64 / (sweep_us / 1e6),
            stats.instructions as f64 / (stats.wall_ms.max(1) as f64 / 1e3) / 1e6,
            wall_s / emu_s,
        );
        println!(
            "    per hop (us, mean of 5 rounds over modules 1..{}): routed request forwarded {}, \
             reply forwarded {}, target turnaround {}; sweep request forwarded {}, subtree reply \
             sent on {} after the child's last reply ({} at the leaf after its request); \
             all forwarding {} (min {}, max {})",
            n - 1,
            fmt_us(mean(&routed.down)),
            fmt_us(mean(&routed.up)),
            fmt_us(mean(&routed.turn)),
            fmt_us(mean(&sweep.down)),
            fmt_us(mean(&sweep.up)),
            fmt_us(mean(&sweep.turn)),
            fmt_us(mean(&all)),
            fmt_us(all.iter().copied().reduce(f64::min)),
            fmt_us(all.iter().copied().reduce(f64::max)),
        );
        let (se, sr, ss) = simulated(n)?;
        println!(
            "{:>3} {:>9} {:>11.2} {:>12} {:>10.3} {:>12.0} {:>13.0}   (meshsim, same chain)",
            n,
            "-",
            se,
            sr,
            ss,
            1e3 / ss,
            n as f64 * 1e3 / ss
        );
        if sampled {
            print_profile(&tc.firmware, &samples, "during the sweeps");
        }
        if timeline {
            print_profile(
                &tc.firmware,
                &hop_samples,
                "from a frame's end to its forwarding's first byte (routed and sweep, both ways)",
            );
        }
        if stats.overruns != 0 || stats.late != 0 {
            println!(
                "    note: {} overruns, {} late bytes",
                stats.overruns, stats.late
            );
        }
    }
    Ok(())
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Routed,
    Sweep,
}

/// Delays in microseconds: forwarding toward the target (`down`), forwarding toward the
/// relay (`up`) and the far end's turnaround (`turn`), one per hop measured.
#[derive(Default)]
struct Delays {
    down: Vec<f64>,
    up: Vec<f64>,
    turn: Vec<f64>,
    /// (module, frame end ns, forwarding start ns) of every hop measured.
    windows: Vec<(usize, u64, u64)>,
}

impl Delays {
    fn extend(&mut self, o: Delays) {
        self.down.extend(o.down);
        self.up.extend(o.up);
        self.turn.extend(o.turn);
        self.windows.extend(o.windows);
    }
}

fn fmt_us(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"))
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Per-hop delays of one routed exchange (request down the chain, reply back) or one sweep
/// (request flooded down, the subtree's last reply going up) in a chain of `n` modules.
fn hop_delays(frames: &[WireFrame], n: usize, kind: Kind) -> Delays {
    // (down?, frame) of the kind asked for; down = request (away from the relay).
    let wanted: Vec<(bool, &WireFrame)> = frames
        .iter()
        .filter_map(|f| {
            let p = decode_frame(&f.bytes).ok()?;
            let down = match (&p, kind) {
                (Packet::Routed(r), Kind::Routed) => r.message.is_request(),
                (Packet::SweepRequest(_), Kind::Sweep) => true,
                (Packet::SweepReply(r), Kind::Sweep) if r.flags & sweep_flags::LAST != 0 => false,
                _ => return None,
            };
            Some((down, f))
        })
        .collect();
    let find = |down: bool, from: usize, to: usize| {
        wanted
            .iter()
            .find(|(d, f)| *d == down && f.from == from && f.to == to)
            .map(|(_, f)| *f)
    };
    let mut windows = Vec::new();
    let mut gap = |a: Option<&WireFrame>, b: Option<&WireFrame>| match (a, b) {
        (Some(a), Some(b)) if b.first_start_ns >= a.end_ns => {
            windows.push((a.to, a.end_ns, b.first_start_ns));
            Some((b.first_start_ns - a.end_ns) as f64 / 1e3)
        }
        _ => None,
    };
    let mut down = Vec::new();
    let mut up = Vec::new();
    for m in 1..n.saturating_sub(1) {
        down.extend(gap(find(true, m - 1, m), find(true, m, m + 1)));
        up.extend(gap(find(false, m + 1, m), find(false, m, m - 1)));
    }
    let turn: Vec<f64> = if n >= 2 {
        gap(find(true, n - 2, n - 1), find(false, n - 1, n - 2))
            .into_iter()
            .collect()
    } else {
        Vec::new()
    };
    Delays {
        down,
        up,
        turn,
        windows,
    }
}

/// Prints the share of samples per function (top 8), or per address without llvm-symbolizer.
fn print_profile(elf: &std::path::Path, samples: &[(u32, u64)], what: &str) {
    use std::io::Write;
    use std::process::{Command, Stdio};
    let total: u64 = samples.iter().map(|s| s.1).sum();
    if total == 0 {
        return;
    }
    let input: String = samples
        .iter()
        .map(|(pc, _)| format!("0x{pc:x}\n"))
        .collect();
    let names: Option<Vec<String>> = (|| {
        let mut child = Command::new("llvm-symbolizer")
            .arg(format!("--obj={}", elf.display()))
            .args(["--functions=linkage", "--no-inlines", "--output-style=GNU"])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .ok()?;
        child.stdin.take()?.write_all(input.as_bytes()).ok()?;
        let out = child.wait_with_output().ok()?;
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        // GNU style: function line, then file:line line, per address.
        let v: Vec<String> = text.lines().step_by(2).map(str::to_string).collect();
        (v.len() == samples.len()).then_some(v)
    })();
    let mut by: std::collections::BTreeMap<String, u64> = Default::default();
    for (i, (pc, k)) in samples.iter().enumerate() {
        let name = names
            .as_ref()
            .map_or_else(|| format!("0x{pc:08x}"), |v| v[i].clone());
        *by.entry(name).or_default() += k;
    }
    let mut v: Vec<_> = by.into_iter().collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.1));
    println!("    module 1 {what} ({total} samples):");
    for (name, k) in v.into_iter().take(12) {
        println!("    {:5.1} %  {name}", 100.0 * k as f64 / total as f64);
    }
}
