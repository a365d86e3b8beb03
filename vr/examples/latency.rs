//! Publish-to-receive latency of the server to one WebSocket client on loopback, and the size
//! of a wall geometry update: `cargo run -p meshtwin-vr --release --example latency [N]`.

use std::f64::consts::PI;
use std::time::{Duration, Instant};

use meshtwin::generate::wall;
use meshtwin::measure::displaced;
use meshtwin_vr::{VrServer, WS_PATH};
use tungstenite::Message;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let scene = wall();
    let geometries: Vec<_> = (0..10)
        .map(|k| {
            let a = 0.01 * k as f64;
            displaced(&scene, |[x, y, _]| {
                a * (PI * x / 1.5).sin() * (PI * y / 3.6).cos()
            })
            .expect("the wall displaces")
        })
        .collect();
    let server = VrServer::start("127.0.0.1:0", scene).expect("the server starts");
    let url = format!("ws://{}{WS_PATH}", server.local_addr());
    let (mut ws, _) = tungstenite::connect(url).expect("the WebSocket opens");
    let topology = ws.read().expect("the topology");
    let mut samples = Vec::with_capacity(n);
    let mut bytes = 0;
    for k in 0..n {
        let t = Instant::now();
        server.publish(&geometries[k % 10]).expect("publish");
        match ws.read().expect("an update") {
            Message::Text(text) => bytes = text.len(),
            other => panic!("unexpected {other:?}"),
        }
        samples.push(t.elapsed());
        std::thread::sleep(Duration::from_millis(5));
    }
    samples.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "{n} updates: publish to received p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; \
         topology {} B, geometry update {bytes} B",
        ms(samples[n / 2]),
        ms(samples[(n * 99) / 100]),
        ms(samples[n - 1]),
        topology.len()
    );
    server.shutdown();
}
