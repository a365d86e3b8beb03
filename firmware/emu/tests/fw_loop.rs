//! Firmware in the loop: the board binary in rp2040js, several modules wired UART to UART,
//! enumerated and read through the relay's USB CDC by the host Requester.
//!
//! Skipped with a message when node, the harness's npm packages or the emulator build of the
//! board binary are missing; with `MESHTWIN_EMU_REQUIRED` set (as `.ci/run` does) a missing
//! piece fails the test instead.

use meshtwin_firmware::calibration::{BandCalibration, StoredState};
use meshtwin_firmware::control::ControlState;
use meshtwin_firmware::host::RequesterConfig;
use meshtwin_firmware::ladder::CELL_UM;
use meshtwin_firmware::packet::{
    BandStatus, CalibrateOp, ConfigKey, Message, NackCode, Query, Record, RecordData, Targets,
    sweep_flags,
};
use meshtwin_firmware::testsupport::Actuator;
use meshtwin_fwemu::{EmuHost, Harness, Link, ModuleSpec, Toolchain, locate, probe_counts};

fn toolchain() -> Option<Toolchain> {
    match locate() {
        Ok(t) => Some(t),
        Err(e) => {
            if std::env::var_os("MESHTWIN_EMU_REQUIRED").is_some() {
                panic!("{e} (MESHTWIN_EMU_REQUIRED is set, so this is a failure)");
            }
            eprintln!("SKIPPED (not run): {e}");
            None
        }
    }
}

/// Cell of band `b` of module `i` in the chain test (distinct everywhere).
fn cell(i: usize, b: usize) -> i32 {
    10 + 7 * i as i32 + 3 * b as i32
}

fn centre_um(cell: i32) -> i32 {
    cell * CELL_UM + CELL_UM / 2
}

const ID_BASE: u64 = 0x5eed_0000_0000_0a00;

fn chain(n: usize) -> (Vec<ModuleSpec>, Vec<Link>) {
    let modules = (0..n)
        .map(|i| ModuleSpec {
            id: ID_BASE + i as u64,
            actuated: false,
            relay: i == 0,
        })
        .collect();
    // Module i's port 1 to module i+1's port 0.
    let links = (0..n.saturating_sub(1))
        .map(|i| ((i, 1u8), (i + 1, 0u8)))
        .collect();
    (modules, links)
}

#[test]
fn four_emulated_modules_enumerate_and_report_their_lengths() {
    let Some(tc) = toolchain() else { return };
    let n = 4;
    let (modules, links) = chain(n);
    let mut h = Harness::spawn(&tc, &modules, &links).expect("harness starts");
    for i in 0..n {
        let counts = core::array::from_fn(|b| probe_counts(Some(centre_um(cell(i, b)))));
        h.set_adc(i, counts).expect("adc table");
    }
    assert!(
        h.wait_usb(100_000).expect("run"),
        "relay USB CDC not configured within 100 ms"
    );
    let mut host = EmuHost::new(h, RequesterConfig::default());

    // Enumeration, the paper's way.
    let (map, failed) = host.enumerate_polled(500_000).expect("enumerate");
    assert!(failed.is_empty(), "routes without answer: {failed:?}");
    assert_eq!(map.relay, ID_BASE);
    assert_eq!(map.modules.len(), n, "map: {map:?}");
    for i in 0..n {
        let m = &map.modules[&(ID_BASE + i as u64)];
        assert_eq!(m.depth, i);
        assert_eq!(m.route.as_slice(), vec![1u8; i].as_slice());
        // The neighbour tables name the wiring: port 0 to the previous module's port 1,
        // port 1 to the next module's port 0.
        let p0 = m.neighbours.ports[0].map(|x| (x.id, x.port));
        let p1 = m.neighbours.ports[1].map(|x| (x.id, x.port));
        assert_eq!(
            p0,
            (i > 0).then(|| (ID_BASE + i as u64 - 1, 1)),
            "module {i}"
        );
        assert_eq!(
            p1,
            (i + 1 < n).then(|| (ID_BASE + i as u64 + 1, 0)),
            "module {i}"
        );
        assert_eq!(m.neighbours.ports[2], None);
        assert_eq!(m.neighbours.ports[3], None);
    }

    // Lengths, one routed read per module: the ADC table the harness serves gives these cells.
    for i in 0..n {
        let route = vec![1u8; i];
        let (reply, rtt_us) = host
            .request(&route, Message::ReadLengths, 500_000)
            .expect("run")
            .unwrap_or_else(|| panic!("no lengths from module {i}"));
        let Message::Reply(Record {
            id,
            data: RecordData::Lengths(l),
        }) = reply
        else {
            panic!("module {i} answered {reply:?}");
        };
        assert_eq!(id, ID_BASE + i as u64);
        assert_eq!(l.status, [BandStatus::Ok; 4], "module {i}");
        let ext: [u16; 4] = core::array::from_fn(|b| (centre_um(cell(i, b)) / 10) as u16);
        assert_eq!(l.extension, ext, "module {i}");
        // L = 2r + g + 2 s_min + (e_oa + e_ia)/2 + (e_ob + e_ib)/2 = 220 mm + ..., in 0.01 mm.
        let expect_len = 22_000 + (ext[0] + ext[1]) / 2 + (ext[2] + ext[3]) / 2;
        assert_eq!(l.length, expect_len, "module {i}");
        assert!(rtt_us > 0);
    }

    // One lengths sweep reaches all of them.
    let s = host
        .sweep(Query::Lengths, 100_000, 2_000, 400_000)
        .expect("sweep");
    let flags = s.last_flags.expect("sweep finished");
    assert_eq!(flags & sweep_flags::INCOMPLETE, 0);
    let mut ids: Vec<u64> = s.records.iter().map(|r| r.id).collect();
    ids.sort();
    assert_eq!(ids, (0..n as u64).map(|i| ID_BASE + i).collect::<Vec<_>>());

    let stats = host.harness.stats().expect("stats");
    assert_eq!(stats.overruns, 0, "{stats:?}");
    assert_eq!(stats.late, 0, "{stats:?}");
}

#[test]
fn actuated_module_drives_its_motors_and_keeps_calibration_in_flash() {
    let Some(tc) = toolchain() else { return };
    let modules = [
        ModuleSpec {
            id: ID_BASE,
            actuated: false,
            relay: true,
        },
        ModuleSpec {
            id: ID_BASE + 1,
            actuated: true,
            relay: false,
        },
    ];
    let mut h = Harness::spawn(&tc, &modules, &[((0, 0), (1, 1))]).expect("harness starts");
    let start = [30, 40, 50, 60].map(|c| probe_counts(Some(centre_um(c))));
    h.set_adc(1, start).expect("adc");
    h.set_adc(0, start).expect("adc");
    assert!(
        h.wait_usb(100_000).expect("run"),
        "relay USB not configured"
    );
    // Let the scans confirm the readings.
    h.run(10_000, &[], false).expect("run");
    let mut host = EmuHost::new(h, RequesterConfig::default());
    let route = [0u8];

    // Motors are off at boot.
    let st = host.harness.status(1).expect("status");
    for m in st.motors {
        assert!(m.enabled && m.pwm_pin, "{m:?}");
        assert_eq!(m.level, 0);
    }

    // A sensing module refuses targets.
    let targets = Targets {
        mask: 0b0101,
        extension: [
            (centre_um(45) / 10) as u16,
            0,
            (centre_um(20) / 10) as u16,
            0,
        ],
        timeout_ms: 2_000,
    };
    let (r, _) = host
        .request(&[], Message::SetTargets(targets), 500_000)
        .expect("run")
        .expect("relay answers");
    assert!(
        matches!(
            r,
            Message::Nack {
                code: NackCode::NotActuated,
                ..
            }
        ),
        "{r:?}"
    );

    // The actuated one drives band 0 out (target above its reading) and band 2 in.
    let (r, _) = host
        .request(&route, Message::SetTargets(targets), 500_000)
        .expect("run")
        .expect("module answers");
    assert!(matches!(r, Message::Ack { .. }), "{r:?}");
    host.harness.run(5_000, &[], false).expect("run");
    let st = host.harness.status(1).expect("status");
    let d0 = st.motors[0].duty_per_mille();
    let d2 = st.motors[2].duty_per_mille();
    assert!(d0 >= 150, "band 0 duty {d0} per mille: {:?}", st.motors);
    assert!(d2 <= -150, "band 2 duty {d2} per mille: {:?}", st.motors);
    assert_eq!(st.motors[1].level, 0);
    assert_eq!(st.motors[3].level, 0);
    // The board's control record says so: bands 0 and 2 driving, at their targets' values.
    let (r, _) = host
        .request(&route, Message::ReadControl, 500_000)
        .expect("run")
        .expect("module answers");
    let Message::Reply(Record {
        data: RecordData::Control(c),
        ..
    }) = r
    else {
        panic!("{r:?}")
    };
    assert_eq!(c.bands[0].state, ControlState::Driving, "{c:?}");
    assert_eq!(c.bands[2].state, ControlState::Driving, "{c:?}");
    assert_eq!(c.bands[0].target, targets.extension[0]);
    assert_eq!(c.bands[2].target, targets.extension[2]);
    assert!(c.bands[0].duty > 0 && c.bands[2].duty < 0, "{c:?}");
    assert_eq!(c.bands[1].state, ControlState::Idle);

    // Stop: every drive off.
    let (r, _) = host
        .request(&route, Message::Stop, 500_000)
        .expect("run")
        .expect("module answers");
    assert!(matches!(r, Message::Ack { .. }), "{r:?}");
    host.harness.run(1_000, &[], false).expect("run");
    let st = host.harness.status(1).expect("status");
    assert!(st.motors.iter().all(|m| m.level == 0), "{:?}", st.motors);

    // Calibration is programmed into the flash page and survives a power cycle.
    let cal = BandCalibration {
        offset_um: -1_500,
        scale_ppm: 1_020_000,
    };
    let (r, _) = host
        .request(
            &route,
            Message::Calibrate(CalibrateOp::Set { band: 2, cal }),
            500_000,
        )
        .expect("run")
        .expect("module answers");
    assert!(matches!(r, Message::Calibration { .. }), "{r:?}");
    host.harness.run(1_000, &[], false).expect("run");
    let page = host.harness.status(1).expect("status").calib_page;
    let stored = StoredState::from_page(&page).expect("a valid calibration page in flash");
    assert_eq!(stored.bands[2], cal);
    assert_eq!(stored.bands[0], BandCalibration::default());

    host.harness.restart(1).expect("restart");
    host.harness.run(20_000, &[], false).expect("run");
    let (r, _) = host
        .request(&route, Message::ReadCalibration, 500_000)
        .expect("run")
        .expect("module answers after restart");
    let Message::Calibration { id, bands } = r else {
        panic!("{r:?}");
    };
    assert_eq!(id, ID_BASE + 1);
    assert_eq!(bands[2], cal);
    // And the reading of band 2 now goes through it: (x - offset) * 1.02.
    let (r, _) = host
        .request(&route, Message::ReadLengths, 500_000)
        .expect("run")
        .expect("lengths");
    let Message::Reply(Record {
        data: RecordData::Lengths(l),
        ..
    }) = r
    else {
        panic!("{r:?}");
    };
    let expect = ((centre_um(50) + 1_500) as i64 * 1_020_000 / 1_000_000) as i32;
    assert_eq!(l.extension[2] as i32, (expect + 5) / 10);
}

#[test]
fn motor_pins_close_the_loop_through_a_modelled_actuator() {
    let Some(tc) = toolchain() else { return };
    // One actuated module that is also the relay.
    let modules = [ModuleSpec {
        id: ID_BASE + 7,
        actuated: true,
        relay: true,
    }];
    let mut h = Harness::spawn(&tc, &modules, &[]).expect("harness starts");
    let fixed = [40, 50, 60].map(|c| probe_counts(Some(centre_um(c))));
    let start_um = centre_um(30) as f64;
    // Band 0 on a lead screw: 150 mm/s at full duty, 0.2 mm backlash, stiction below 100 per mille.
    let mut act = Actuator::new(start_um, 150_000.0, 200.0, 100.0);
    let counts = |x: f64| {
        [
            probe_counts(Some(x.round() as i32)),
            fixed[0],
            fixed[1],
            fixed[2],
        ]
    };
    h.set_adc(0, counts(act.position_um)).expect("adc");
    assert!(
        h.wait_usb(100_000).expect("run"),
        "relay USB not configured"
    );
    h.run(10_000, &[], false).expect("run");
    let mut host = EmuHost::new(h, RequesterConfig::default());
    let (r, _) = host
        .request(
            &[],
            Message::Configure {
                key: ConfigKey::MaxSpeedUmPerS,
                value: 100_000,
            },
            500_000,
        )
        .expect("run")
        .expect("configure answered");
    assert!(matches!(r, Message::Ack { .. }), "{r:?}");

    let target_um = 71_000;
    let targets = Targets {
        mask: 0b0001,
        extension: [(target_um / 10) as u16, 0, 0, 0],
        timeout_ms: 2_000,
    };
    let (r, _) = host
        .request(&[], Message::SetTargets(targets), 500_000)
        .expect("run")
        .expect("targets answered");
    assert!(matches!(r, Message::Ack { .. }), "{r:?}");

    // 1 ms steps: the band moves at the duty the pins show, the ADC follows the band.
    let step_us = 1_000;
    let mut max_duty = 0;
    let mut reversed = false;
    let mut settled_at = None;
    for k in 0..300 {
        let st = host.harness.status(0).expect("status");
        let duty = st.motors[0].duty_per_mille();
        max_duty = max_duty.max(duty);
        reversed |= duty < 0;
        assert!(st.motors[1..].iter().all(|m| m.level == 0));
        act.step(duty as i16, step_us as f64 / 1e6);
        host.harness
            .set_adc(0, counts(act.position_um))
            .expect("adc");
        host.harness.run(step_us, &[], false).expect("run");
        if duty == 0 && (act.position_um - target_um as f64).abs() < 2_000.0 {
            settled_at.get_or_insert(k);
        }
        if settled_at.is_some_and(|s| k > s + 20) {
            break;
        }
    }
    let settled = settled_at.unwrap_or_else(|| {
        panic!(
            "band did not settle at {target_um} um: at {} um",
            act.position_um
        )
    });
    assert!(
        max_duty >= 500,
        "the move ran at {max_duty} per mille at most"
    );
    assert!(!reversed, "the drive reversed on a move in one direction");
    // The rate limit (100 mm/s) makes 10 mm last at least 100 ms.
    assert!(settled >= 90, "settled after {settled} ms");
    // Held: the motor stays off and the band where it stopped.
    let st = host.harness.status(0).expect("status");
    assert_eq!(st.motors[0].level, 0);
    assert!(
        (act.position_um - target_um as f64).abs() < 2_000.0,
        "{} um",
        act.position_um
    );
}

#[test]
fn the_harness_refuses_bad_input_with_a_reason() {
    let Some(tc) = toolchain() else { return };
    let relay = [ModuleSpec {
        id: 1,
        actuated: false,
        relay: true,
    }];
    // Not an ELF file.
    let not_elf = Toolchain {
        firmware: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml"),
        ..tc.clone()
    };
    match Harness::spawn(&not_elf, &relay, &[]) {
        Err(meshtwin_fwemu::EmuError::Refused { op, message }) => {
            assert_eq!(op, "init");
            assert!(message.contains("ELF"), "{message}");
        }
        other => panic!("expected a refusal, got {:?}", other.err()),
    }
    // A link on a PIO port, and a module without a relay.
    match Harness::spawn(&tc, &relay, &[((0, 2), (0, 3))]) {
        Err(meshtwin_fwemu::EmuError::Refused { message, .. }) => {
            assert!(message.contains("not a hardware UART"), "{message}")
        }
        other => panic!("expected a refusal, got {:?}", other.err()),
    }
    let no_relay = [ModuleSpec {
        relay: false,
        ..relay[0]
    }];
    assert!(Harness::spawn(&tc, &no_relay, &[]).is_err());
    // Commands to a module that does not exist.
    let mut h = Harness::spawn(&tc, &relay, &[]).expect("harness starts");
    assert!(h.status(5).is_err());
    assert!(h.set_adc(3, [[0; 4]; 4]).is_err());
    // Host bytes before the relay's USB is configured.
    assert!(h.run(10, &[0x00], false).is_err());
}
