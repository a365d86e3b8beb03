//! Figures of the board binary in the rp2040js emulator, for chains of N modules (relay first,
//! module i's UART1 to module i+1's UART0, 1 Mbaud): time until the relay's USB CDC is
//! configured, polled enumeration, a routed lengths read of the farthest module, and back-to-back
//! lengths sweeps (records per second of emulated time), with the emulator's speed; and the
//! same figures from the discrete-event simulator (`meshtwin-meshsim`, default settings) for
//! the same chain, to compare its timing model with the real binary.
//!
//! ```sh
//! cargo run --release -p meshtwin-fwemu --example emubench [-- 2 4 8]
//! ```

use std::time::Instant;

use anyhow::{Context, bail};
use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::packet::ModuleKind;
use meshtwin_firmware::packet::{Message, Query, sweep_flags};
use meshtwin_fwemu::{EmuHost, Harness, ModuleSpec, locate, probe_counts};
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
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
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
        let (_, rtt) = host
            .request(&far, Message::ReadLengths, 500_000)?
            .context("farthest module did not answer")?;

        let sweeps = 20;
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
        if stats.overruns != 0 || stats.late != 0 {
            println!(
                "    note: {} overruns, {} late bytes",
                stats.overruns, stats.late
            );
        }
    }
    Ok(())
}
