//! The page in headless Chromium with an emulated headset (iwer), driven by playwright-core
//! (`vr/test/webxr.mjs`): it receives the wall's topology and a reconstructed geometry, enters
//! an immersive-vr session, draws a second geometry, its screenshot is not blank, and it
//! reconnects to a server restarted on the same port.
//!
//! Needs node, Chromium (`/usr/bin/chromium` or `MESHTWIN_CHROMIUM`) and `npm ci` in
//! `vr/test/`. Without them it prints `SKIPPED (not run): ...` and passes, unless
//! `MESHTWIN_VR_REQUIRED` is set (as `.ci/run` sets it): then it fails.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use meshtwin::generate::wall;
use meshtwin_vr::VrServer;
use serde_json::Value;

/// Kills the harness when the test ends, however it ends.
struct Harness {
    child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<Value>,
}

impl Drop for Harness {
    fn drop(&mut self) {
        drop(self.stdin.take());
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Harness {
    fn expect(&self, step: &str, within: Duration) -> Value {
        let line = self
            .lines
            .recv_timeout(within)
            .unwrap_or_else(|e| panic!("no {step:?} from the harness within {within:?}: {e}"));
        assert_eq!(line["step"], step, "harness said {line}");
        line
    }
}

fn missing() -> Option<String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("test");
    let chromium = std::env::var_os("MESHTWIN_CHROMIUM")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"));
    if !chromium.exists() {
        return Some(format!(
            "no Chromium at {} (apt-get install chromium, or set MESHTWIN_CHROMIUM)",
            chromium.display()
        ));
    }
    match Command::new("node").arg("--version").output() {
        Ok(o) if o.status.success() => {}
        _ => return Some("no node on the PATH".into()),
    }
    for package in ["playwright-core", "iwer"] {
        if !dir.join("node_modules").join(package).is_dir() {
            return Some(format!("no {package}: run `npm ci` in {}", dir.display()));
        }
    }
    None
}

#[test]
fn the_page_shows_the_live_mesh_in_an_emulated_headset() {
    if let Some(why) = missing() {
        if std::env::var_os("MESHTWIN_VR_REQUIRED").is_some() {
            panic!("MESHTWIN_VR_REQUIRED is set but the browser test cannot run: {why}");
        }
        println!("SKIPPED (not run): {why}");
        return;
    }
    let scene = wall();
    let geometries = common::reconstructed(&scene, &[0.06, 0.12]);
    let server = VrServer::start("127.0.0.1:0", scene).unwrap();
    assert_eq!(server.publish(&geometries[0]).unwrap(), 1);

    let out = std::env::temp_dir().join(format!("meshtwin-vr-{}.png", std::process::id()));
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("test");
    let mut child = Command::new("node")
        .arg("webxr.mjs")
        .arg(server.url())
        .arg(&out)
        .current_dir(&dir)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("node starts");
    let stdout = child.stdout.take().unwrap();
    let (tx, lines) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            match serde_json::from_str::<Value>(&line) {
                Ok(v) => {
                    if tx.send(v).is_err() {
                        break;
                    }
                }
                Err(_) => eprintln!("harness: {line}"),
            }
        }
    });
    let stdin = child.stdin.take();
    let mut harness = Harness {
        child,
        stdin,
        lines,
    };

    let loaded = harness.expect("loaded", Duration::from_secs(40));
    let s = &loaded["status"];
    assert_eq!(s["members"], 54, "{loaded}");
    assert_eq!(s["vertices"], 42);
    assert_eq!(s["name"], "wall");
    assert_eq!(s["seq"], 1, "the late joiner got the latest geometry");
    assert_eq!(s["drawnSeq"], 1);
    assert_eq!(s["errors"].as_array().unwrap().len(), 0, "{loaded}");

    let presenting = harness.expect("presenting", Duration::from_secs(30));
    let s = &presenting["status"];
    assert_eq!(s["xr"], "presenting", "{presenting}");
    assert!(s["xrFrames"].as_u64().unwrap() > 5);

    let published = Instant::now();
    let seq = server.publish(&geometries[1]).unwrap();
    assert_eq!(seq, 2);
    writeln!(harness.stdin.as_mut().unwrap(), "published {seq}").unwrap();
    let done = harness.expect("done", Duration::from_secs(30));
    let wall_clock = published.elapsed();
    let s = &done["status"];
    assert_eq!(s["seq"], 2, "{done}");
    assert_eq!(s["drawnSeq"], 2);
    assert_eq!(s["updates"], 2);
    assert_eq!(s["connections"], 1, "no reconnect needed");
    assert_eq!(s["xr"], "presenting", "still in the session");
    assert!(
        s["xrFrames"].as_u64().unwrap() > done["xrFramesBefore"].as_u64().unwrap(),
        "the XR loop kept running"
    );
    assert_eq!(s["errors"].as_array().unwrap().len(), 0, "{done}");

    let px = &done["pixels"];
    let variance = px["variance"].as_f64().unwrap();
    let coloured = px["coloured"].as_f64().unwrap();
    assert!(variance > 50.0, "the screenshot is close to blank: {px}");
    assert!(coloured > 0.002, "few member-coloured pixels: {px}");

    // The page tells the server when it drew an update; the server times it.
    let deadline = Instant::now() + Duration::from_secs(5);
    let shown = loop {
        match server.stats().last_shown {
            Some(s) if s.seq == 2 => break s,
            _ if Instant::now() > deadline => panic!("no shown reply for update 2"),
            _ => std::thread::sleep(Duration::from_millis(5)),
        }
    };
    println!(
        "webxr: update 2 publish to drawn-and-acknowledged {:.1} ms (server), publish to arrival \
         {:.1} ms (page clock), harness saw it after {} ms, {:?} until the harness's report; \
         {:.0} XR frames/s; screenshot {}x{} variance {variance:.0}, {:.1}% member-coloured \
         pixels: {}",
        shown.latency.as_secs_f64() * 1e3,
        s["lastLatencyMs"].as_f64().unwrap_or(f64::NAN),
        done["waitedMs"],
        wall_clock,
        (s["xrFrames"].as_f64().unwrap() - done["xrFramesBefore"].as_f64().unwrap())
            / done["settleSeconds"].as_f64().unwrap(),
        px["width"],
        px["height"],
        coloured * 100.0,
        out.display()
    );
    let addr = server.local_addr();
    server.shutdown();

    // A new server on the same port: the page reconnects and takes its state.
    let server = VrServer::start(addr, wall()).unwrap();
    let seq = server.publish(&geometries[0]).unwrap();
    writeln!(harness.stdin.as_mut().unwrap(), "restarted {seq}").unwrap();
    let back = harness.expect("reconnected", Duration::from_secs(20));
    assert_eq!(back["status"]["seq"], 1, "{back}");
    assert_eq!(back["status"]["connections"], 2);
    assert_eq!(
        back["status"]["errors"].as_array().unwrap().len(),
        0,
        "{back}"
    );
    println!(
        "webxr: reconnected to a restarted server after {} ms",
        back["waitedMs"]
    );
    server.shutdown();
}

#[test]
fn the_vendored_three_is_the_pinned_npm_release() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let npm = root.join("test/node_modules/three");
    if !npm.is_dir() {
        if std::env::var_os("MESHTWIN_VR_REQUIRED").is_some() {
            panic!(
                "MESHTWIN_VR_REQUIRED is set but {} is missing",
                npm.display()
            );
        }
        println!(
            "SKIPPED (not run): no {}: run `npm ci` in vr/test",
            npm.display()
        );
        return;
    }
    let lock: Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("test/package-lock.json")).unwrap(),
    )
    .unwrap();
    let pinned = lock["packages"]["node_modules/three"]["version"]
        .as_str()
        .unwrap()
        .to_owned();
    let installed: Value =
        serde_json::from_str(&std::fs::read_to_string(npm.join("package.json")).unwrap()).unwrap();
    assert_eq!(installed["version"], pinned.as_str());
    for (vendored, from) in [
        ("three.module.js", "build/three.module.js"),
        ("three.core.js", "build/three.core.js"),
        ("three-LICENSE", "LICENSE"),
        ("OrbitControls.js", "examples/jsm/controls/OrbitControls.js"),
    ] {
        let a = std::fs::read(root.join("web/vendor").join(vendored)).unwrap();
        let b = std::fs::read(npm.join(from)).unwrap();
        assert!(
            a == b,
            "web/vendor/{vendored} differs from three@{pinned}'s {from}"
        );
    }
}
