//! Serves the page with the wall being sculpted: a bulge grows and relaxes, each state measured
//! band by band and reconstructed, published at 10 Hz.
//! `cargo run -p meshtwin-vr --example serve [ADDR] [SECONDS]` (default 127.0.0.1:8080, 60 s).

use std::f64::consts::PI;
use std::time::{Duration, Instant};

use meshtwin::generate::wall;
use meshtwin::measure::{displaced, measure};
use meshtwin::{Options, Reconstructor};
use meshtwin_vr::VrServer;

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .init();
    let mut args = std::env::args().skip(1);
    let addr = args.next().unwrap_or_else(|| "127.0.0.1:8080".into());
    let seconds: f64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let scene = wall();
    let server = match VrServer::start(addr.as_str(), scene.clone()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            std::process::exit(1);
        }
    };
    println!("open {}", server.url());
    let (w, h) = (1.5, 1.8);
    let mut rec = Reconstructor::new(scene.clone());
    let started = Instant::now();
    let mut k = 0u64;
    while started.elapsed().as_secs_f64() < seconds {
        let t = k as f64 / 10.0;
        let a = 0.06 * (1.0 - (2.0 * PI * t / 8.0).cos());
        let bump =
            |[x, y, _]: [f64; 3]| a * (PI * x / w).sin() * (PI * (h - y) / (2.0 * h)).sin().powi(2);
        let geometry = displaced(&scene, bump)
            .and_then(|d| measure(&scene, &d))
            .and_then(|f| rec.solve(&f, &Options::default()));
        match geometry.map(|g| server.publish(&g)) {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => eprintln!("{e}"),
            Err(e) => eprintln!("frame {k}: {e}"),
        }
        k += 1;
        let next = Duration::from_millis(100 * k);
        if let Some(wait) = next.checked_sub(started.elapsed()) {
            std::thread::sleep(wait);
        }
    }
    println!("{:?}", server.stats());
    server.shutdown();
}
