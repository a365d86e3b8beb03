//! The server without a browser: a WebSocket client from tungstenite, and raw HTTP.

mod common;

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use meshtwin::generate::wall;
use meshtwin_vr::{Colouring, VrError, VrServer, WS_PATH};
use serde_json::Value;
use tungstenite::{Message, WebSocket, stream::MaybeTlsStream};

type Client = WebSocket<MaybeTlsStream<TcpStream>>;

fn connect(server: &VrServer) -> Client {
    let url = format!("ws://{}{WS_PATH}", server.local_addr());
    let (ws, _) = tungstenite::connect(url).expect("the WebSocket opens");
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    }
    ws
}

fn next_json(ws: &mut Client) -> Value {
    loop {
        match ws.read().expect("a message within the timeout") {
            Message::Text(t) => return serde_json::from_str(t.as_str()).expect("JSON"),
            Message::Ping(_) | Message::Pong(_) => continue,
            other => panic!("unexpected message {other:?}"),
        }
    }
}

fn http(server: &VrServer, request: &[u8]) -> (String, Vec<u8>) {
    let mut s = TcpStream::connect(server.local_addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(request).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let split = out
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&out[..split]).into_owned();
    (head, out[split + 4..].to_vec())
}

#[test]
fn late_joiner_gets_topology_then_latest_geometry() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    assert_eq!(server.publish(&common::designed(&scene, 0.02)).unwrap(), 1);
    assert_eq!(server.publish(&common::designed(&scene, 0.05)).unwrap(), 2);
    let mut ws = connect(&server);
    let topo = next_json(&mut ws);
    assert_eq!(topo["format"], "meshtwin/vr@1");
    assert_eq!(topo["kind"], "topology");
    assert_eq!(topo["members"].as_array().unwrap().len(), 54);
    assert_eq!(topo["vertices"].as_array().unwrap().len(), 42);
    // Top row and both sides: 5 + 6 + 6 frame sides between anchors.
    assert_eq!(topo["frame"].as_array().unwrap().len(), 17);
    let g = next_json(&mut ws);
    assert_eq!(g["kind"], "geometry");
    assert_eq!(g["seq"], 2, "the latest, not the first");
    let designed = common::designed(&scene, 0.05);
    assert_eq!(
        g["members"][10][3][2].as_f64().unwrap(),
        designed.members[10][3][2]
    );
    assert_eq!(g["colour"]["values"].as_array().unwrap().len(), 54);
    // The wall faces +z; a normal per vertex.
    for n in g["normals"].as_array().unwrap() {
        assert!(n[2].as_f64().unwrap() > 0.9, "normal {n}");
    }
    server.publish(&designed).unwrap();
    assert_eq!(next_json(&mut ws)["seq"], 3);
}

#[test]
fn every_client_gets_every_live_update() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    let mut a = connect(&server);
    let mut b = connect(&server);
    for ws in [&mut a, &mut b] {
        assert_eq!(next_json(ws)["kind"], "topology");
    }
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.stats().clients < 2 {
        assert!(Instant::now() < deadline, "both clients registered");
        std::thread::sleep(Duration::from_millis(5));
    }
    for k in 1..=5u64 {
        server
            .publish(&common::designed(&scene, 0.01 * k as f64))
            .unwrap();
        for ws in [&mut a, &mut b] {
            assert_eq!(next_json(ws)["seq"], k);
        }
    }
    let stats = server.stats();
    assert_eq!(
        (stats.clients, stats.connections, stats.published),
        (2, 2, 5)
    );
}

#[test]
fn a_client_that_does_not_read_never_blocks_the_publisher_and_gets_the_latest() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    let mut idle = connect(&server);
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.stats().clients < 1 {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(5));
    }
    let geometries: Vec<_> = (0..4)
        .map(|k| common::designed(&scene, 0.03 * k as f64))
        .collect();
    // About 18 kB an update: 1000 of them (18 MB) are far more than the socket buffers hold
    // (on this machine about 250 updates fit in the kernel's send and receive buffers), so a
    // publisher that wrote to the client itself would stall here.
    let (done, finished) = mpsc::channel();
    let publisher = std::thread::spawn(move || {
        for k in 0..1000 {
            server.publish(&geometries[k % 4]).unwrap();
        }
        done.send(()).unwrap();
        server
    });
    finished
        .recv_timeout(Duration::from_secs(30))
        .expect("1000 publishes finished while the client read nothing");
    let server = publisher.join().unwrap();
    let mut seqs = Vec::new();
    assert_eq!(next_json(&mut idle)["kind"], "topology");
    while seqs.last() != Some(&1000) {
        let g = next_json(&mut idle);
        seqs.push(g["seq"].as_u64().unwrap());
    }
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "in order: {seqs:?}");
    assert!(
        seqs.len() < 1000,
        "old states were skipped: {} sent",
        seqs.len()
    );
    println!(
        "a client that read nothing during 1000 publishes then received {} of them",
        seqs.len()
    );
    drop(server);
}

#[test]
fn bad_client_messages_are_ignored() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    let geometry = common::designed(&scene, 0.02);
    let mut ws = connect(&server);
    next_json(&mut ws);
    server.publish(&geometry).unwrap();
    assert_eq!(next_json(&mut ws)["seq"], 1);
    for bad in [
        "not json",
        r#"{"format":"meshtwin/vr@2","kind":"shown","seq":1}"#,
        r#"{"format":"meshtwin/vr@1","kind":"dance","seq":1}"#,
        r#"{"format":"meshtwin/vr@1","kind":"shown","seq":99}"#,
        r#"{"format":"meshtwin/vr@1","kind":"shown","seq":-1}"#,
        r#"{"format":"meshtwin/vr@1","kind":"shown","seq":1,"extra":true}"#,
    ] {
        ws.send(Message::text(bad)).unwrap();
    }
    ws.send(Message::binary(vec![0u8, 159, 146, 150])).unwrap();
    ws.send(Message::text(
        r#"{"format":"meshtwin/vr@1","kind":"shown","seq":1}"#,
    ))
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while server.stats().last_shown.is_none() {
        assert!(Instant::now() < deadline, "the good reply was counted");
        std::thread::sleep(Duration::from_millis(5));
    }
    let stats = server.stats();
    assert_eq!(stats.ignored, 7);
    assert_eq!(stats.last_shown.unwrap().seq, 1);
    // Still served.
    server.publish(&geometry).unwrap();
    assert_eq!(next_json(&mut ws)["seq"], 2);
}

#[test]
fn http_serves_the_page_and_its_vendored_assets_and_refuses_the_rest() {
    let server = VrServer::start("127.0.0.1:0", wall()).unwrap();
    let (head, body) = http(&server, b"GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(head.contains("text/html"));
    let page = String::from_utf8(body).unwrap();
    assert!(page.contains("Enter VR") && page.contains("/vendor/three.module.js"));
    assert!(!page.contains("https://"), "no CDN");
    let (head, body) = http(
        &server,
        b"GET /vendor/three.module.js HTTP/1.1\r\nHost: x\r\n\r\n",
    );
    assert!(head.starts_with("HTTP/1.1 200") && head.contains("text/javascript"));
    assert!(String::from_utf8_lossy(&body).contains("from './three.core.js'"));
    let (head, _) = http(
        &server,
        b"GET /vendor/OrbitControls.js HTTP/1.1\r\nHost: x\r\n\r\n",
    );
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    let (head, body) = http(&server, b"HEAD /app.js HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 200") && body.is_empty());
    let (head, _) = http(&server, b"GET /../Cargo.toml HTTP/1.1\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 404"), "{head}");
    let (head, _) = http(&server, b"POST / HTTP/1.1\r\nContent-Length: 0\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 405"), "{head}");
    let (head, _) = http(&server, b"\x00\x01garbage\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 400"), "{head}");
    let (head, _) = http(&server, b"GET /ws HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 400"), "{head}");
    // And still up.
    let (head, _) = http(&server, b"GET /index.html HTTP/1.1\r\n\r\n");
    assert!(head.starts_with("HTTP/1.1 200"));
}

#[test]
fn geometries_that_do_not_fit_are_refused() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    let good = common::designed(&scene, 0.02);
    let mut short = good.clone();
    short.members.pop();
    assert!(matches!(server.publish(&short), Err(VrError::Geometry(_))));
    let mut nan = good.clone();
    nan.vertices[3][1] = f64::NAN;
    assert!(matches!(server.publish(&nan), Err(VrError::Geometry(_))));
    let colour = Colouring {
        label: "residual".into(),
        values: vec![Some(1.0); 53],
        range: [0.0, 1.0],
    };
    assert!(matches!(
        server.publish_coloured(&good, colour),
        Err(VrError::Geometry(_))
    ));
    let colour = Colouring {
        label: "residual".into(),
        values: vec![None; 54],
        range: [1.0, 1.0],
    };
    assert!(server.publish_coloured(&good, colour).is_err());
    assert_eq!(server.stats().published, 0, "nothing refused was counted");
    let colour = Colouring {
        label: "residual".into(),
        values: (0..54).map(|i| (i % 3 != 0).then_some(i as f64)).collect(),
        range: [0.0, 53.0],
    };
    assert_eq!(server.publish_coloured(&good, colour).unwrap(), 1);
}

#[test]
fn shutdown_closes_the_pages_sockets_and_the_port() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene).unwrap();
    let addr = server.local_addr();
    let mut ws = connect(&server);
    next_json(&mut ws);
    let started = Instant::now();
    server.shutdown();
    assert!(started.elapsed() < Duration::from_secs(5));
    match ws.read() {
        Ok(Message::Close(_)) | Err(_) => {}
        Ok(other) => panic!("expected the close, got {other:?}"),
    }
    assert!(TcpStream::connect(addr).is_err(), "the port is closed");
}

#[test]
fn connections_beyond_the_limit_are_refused_and_the_rest_still_served() {
    let scene = wall();
    let server = VrServer::start("127.0.0.1:0", scene.clone()).unwrap();
    // Connections that never send a request hold their threads (up to the request timeout).
    let idle: Vec<TcpStream> = (0..meshtwin_vr::MAX_CONNECTIONS)
        .map(|_| TcpStream::connect(server.local_addr()).unwrap())
        .collect();
    let deadline = Instant::now() + Duration::from_secs(10);
    let head = loop {
        let (head, _) = http(&server, b"GET / HTTP/1.1\r\n\r\n");
        if head.starts_with("HTTP/1.1 503") || Instant::now() > deadline {
            break head;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(head.starts_with("HTTP/1.1 503"), "{head}");
    drop(idle);
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let (head, _) = http(&server, b"GET / HTTP/1.1\r\n\r\n");
        if head.starts_with("HTTP/1.1 200") {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "served again once the idle ones left: {head}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}
