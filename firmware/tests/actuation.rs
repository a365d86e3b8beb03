//! Commands on one T-Module and the closed band loop against the actuator model.

use meshtwin_firmware::ModuleConfig;
use meshtwin_firmware::calibration::StoredState;
use meshtwin_firmware::control::{ControlFault, ControlState};
use meshtwin_firmware::host::{Event, Requester, RequesterConfig};
use meshtwin_firmware::packet::*;
use meshtwin_firmware::testsupport::{Actuator, Rig};

/// Sends one command to the rig's module over its USB port and returns the reply.
fn command(rig: &mut Rig, host: &mut Requester, m: Message) -> Message {
    let tag = host.send(&[], m, rig.now_us).unwrap();
    let mut buf = [0u8; 2048];
    let n = host.pop_tx(&mut buf);
    rig.module.receive(USB_PORT, &buf[..n], rig.now_us);
    rig.service();
    let n = rig.module.pop_tx(USB_PORT, &mut buf);
    for &b in &buf[..n] {
        if let Some(Event::Reply {
            tag: t, message, ..
        }) = host.receive_byte(b, rig.now_us)
        {
            assert_eq!(t, tag);
            return message;
        }
    }
    panic!("no reply to {m:?}");
}

fn lengths(rig: &mut Rig, host: &mut Requester) -> Lengths {
    match command(rig, host, Message::ReadLengths) {
        Message::Reply(Record {
            data: RecordData::Lengths(l),
            ..
        }) => l,
        other => panic!("{other:?}"),
    }
}

/// The module's control record, read over its USB port.
fn control(rig: &mut Rig, host: &mut Requester) -> ControlStatus {
    match command(rig, host, Message::ReadControl) {
        Message::Reply(Record {
            data: RecordData::Control(c),
            id: 77,
        }) => c,
        other => panic!("{other:?}"),
    }
}

fn actuated_rig() -> Rig {
    let cfg = ModuleConfig {
        id: 77,
        kind: ModuleKind::Actuated,
        bands: 0x0F,
    };
    let mut rig = Rig::new(cfg, 40_000.0, 3);
    rig.noise_counts = 4.0;
    rig.actuators = Some(std::array::from_fn(|_| {
        Actuator::new(40_000.0, 60_000.0, 600.0, 120.0)
    }));
    rig.run_until(20_000);
    rig
}

#[test]
fn sensing_commands_read_calibrate_and_configure() {
    let cfg = ModuleConfig {
        id: 5,
        kind: ModuleKind::Sensing,
        bands: 0x0F,
    };
    let mut rig = Rig::new(cfg, 0.0, 1);
    rig.positions_um = [50_500.0, 40_900.0, 10_100.0, 30_000.0];
    rig.noise_counts = 6.0;
    rig.run_until(20_000);
    let mut host = Requester::new(RequesterConfig::default());
    let l = lengths(&mut rig, &mut host);
    assert_eq!(l.status, [BandStatus::Ok; 4]);
    // Cell centres: 51, 41, 11, 31 mm.
    assert_eq!(l.extension, [5100, 4100, 1100, 3100]);
    assert_eq!(l.length, 22_000 + (5100 + 4100) / 2 + (1100 + 3100) / 2);
    assert_eq!(l.bend, [200, -400]);

    // Zero every band where it stands; the page written to flash holds the offsets.
    let reply = command(
        &mut rig,
        &mut host,
        Message::Calibrate(CalibrateOp::ZeroAt {
            band: 0xFF,
            extension: 0,
        }),
    );
    let Message::Calibration { id: 5, bands } = reply else {
        panic!("{reply:?}")
    };
    assert_eq!(bands.map(|b| b.offset_um), [51_000, 41_000, 11_000, 31_000]);
    let stored = StoredState::from_page(rig.flash.as_ref().unwrap()).unwrap();
    assert_eq!(stored.bands, bands);
    assert_eq!(lengths(&mut rig, &mut host).extension, [0; 4]);

    // Configure: out of range refused, in range applied and stored.
    let bad = command(
        &mut rig,
        &mut host,
        Message::Configure {
            key: ConfigKey::Oversample,
            value: 20,
        },
    );
    assert_eq!(
        bad,
        Message::Nack {
            id: 5,
            command: mtype::CONFIGURE,
            code: NackCode::BadArgument
        }
    );
    let ok = command(
        &mut rig,
        &mut host,
        Message::Configure {
            key: ConfigKey::Oversample,
            value: 9,
        },
    );
    assert_eq!(
        ok,
        Message::Ack {
            id: 5,
            command: mtype::CONFIGURE
        }
    );
    assert_eq!(rig.module.settings().oversample, 9);
    assert_eq!(
        StoredState::from_page(rig.flash.as_ref().unwrap())
            .unwrap()
            .settings
            .oversample,
        9
    );
    let before = rig.samples;
    rig.run_until(rig.now_us + 2_000);
    assert_eq!(
        rig.samples - before,
        8 * 9,
        "one scan = 8 switch settings x 9 samples"
    );

    // A sensing module refuses targets.
    let t = Targets {
        mask: 1,
        extension: [100, 0, 0, 0],
        timeout_ms: 10,
    };
    let nack = command(&mut rig, &mut host, Message::SetTargets(t));
    assert_eq!(
        nack,
        Message::Nack {
            id: 5,
            command: mtype::SET_TARGETS,
            code: NackCode::NotActuated
        }
    );

    // Raw counts: band 0 at 50.5 mm has probe A on node 6 (983) and B floating.
    let Message::Reply(Record {
        data: RecordData::Raw(raw),
        ..
    }) = command(&mut rig, &mut host, Message::ReadRaw)
    else {
        panic!()
    };
    let c = raw.counts[0];
    assert!(
        (c[0] as i32 - 983).abs() < 20 && (c[1] as i32 - 983).abs() < 20,
        "{c:?}"
    );
    assert!(c[2] < 30 && c[3] > 4060, "{c:?}");

    // A lifted head reads floating after the hysteresis.
    rig.detached[3] = true;
    rig.run_until(rig.now_us + 10_000);
    let l = lengths(&mut rig, &mut host);
    assert_eq!(l.status[3], BandStatus::Floating);
    assert_eq!(l.bend[1], BEND_UNKNOWN);
}

#[test]
fn the_band_loop_reaches_its_targets_within_the_rate_limit() {
    let mut rig = actuated_rig();
    let mut host = Requester::new(RequesterConfig::default());
    let t = Targets {
        mask: 0b0101,
        extension: [12_000, 0, 8_000, 0],
        timeout_ms: 5_000,
    };
    let ack = command(&mut rig, &mut host, Message::SetTargets(t));
    assert_eq!(
        ack,
        Message::Ack {
            id: 77,
            command: mtype::SET_TARGETS
        }
    );
    let mut max_speed: f64 = 0.0;
    let mut prev = rig.position(0);
    for _ in 0..40 {
        let t0 = rig.now_us;
        rig.run_until(t0 + 100_000);
        let p = rig.position(0);
        max_speed = max_speed.max((p - prev).abs() / 0.1);
        prev = p;
    }
    let states = rig.module.control_states();
    assert_eq!(states[0], ControlState::Holding);
    assert_eq!(states[2], ControlState::Holding);
    assert_eq!(states[1], ControlState::Idle);
    assert!(
        (rig.position(0) - 120_000.0).abs() <= 2_000.0,
        "band 0 at {}",
        rig.position(0)
    );
    assert!(
        (rig.position(2) - 80_000.0).abs() <= 2_000.0,
        "band 2 at {}",
        rig.position(2)
    );
    assert!((rig.position(1) - 40_000.0).abs() < 1.0, "band 1 moved");
    assert_eq!(rig.motor, [0; 4]);
    // Default rate limit 50 mm/s (the actuator could do 60).
    assert!(max_speed <= 55_000.0, "peak {max_speed} um/s");
    assert!(max_speed >= 40_000.0, "peak {max_speed} um/s");
}

#[test]
fn faults_stop_the_motor_safely() {
    // Floating head while driving.
    let mut rig = actuated_rig();
    let mut host = Requester::new(RequesterConfig::default());
    let t = Targets {
        mask: 1,
        extension: [15_000, 0, 0, 0],
        timeout_ms: 5_000,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 300_000);
    assert_ne!(rig.motor[0], 0);
    rig.detached[0] = true;
    rig.run_until(rig.now_us + 20_000);
    assert_eq!(
        rig.module.control_states()[0],
        ControlState::Stopped(ControlFault::Sensor)
    );
    assert_eq!(rig.motor[0], 0);
    let p = rig.position(0);
    rig.run_until(rig.now_us + 200_000);
    assert_eq!(rig.position(0), p, "band moved after the safe stop");

    // Implausible jump: the band is yanked 30 mm between two scans.
    let mut rig = actuated_rig();
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 300_000);
    if let Some(a) = &mut rig.actuators {
        a[0].position_um += 30_000.0;
        a[0].motor_um += 30_000.0;
    }
    rig.run_until(rig.now_us + 20_000);
    assert_eq!(
        rig.module.control_states()[0],
        ControlState::Stopped(ControlFault::ImplausibleJump)
    );
    assert_eq!(rig.motor[0], 0);

    // Timeout: 100 ms is too short for 110 mm.
    let mut rig = actuated_rig();
    let t = Targets {
        mask: 1,
        extension: [15_000, 0, 0, 0],
        timeout_ms: 100,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 300_000);
    assert_eq!(
        rig.module.control_states()[0],
        ControlState::Stopped(ControlFault::Timeout)
    );
    assert_eq!(rig.motor[0], 0);

    // Stop command.
    let mut rig = actuated_rig();
    let t = Targets {
        mask: 1,
        extension: [15_000, 0, 0, 0],
        timeout_ms: 5_000,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 100_000);
    assert_eq!(
        command(&mut rig, &mut host, Message::Stop),
        Message::Ack {
            id: 77,
            command: mtype::STOP
        }
    );
    assert_eq!(rig.motor, [0; 4]);
    assert_eq!(rig.module.control_states()[0], ControlState::Idle);
}

#[test]
fn a_stale_reading_stops_the_controller() {
    use meshtwin_firmware::control::{BandController, ControlParams};
    use meshtwin_firmware::sensing::BandReading;
    let mut c = BandController::new(ControlParams::default());
    c.set_target(100_000, 40_000, 0, 10_000_000);
    let r = BandReading {
        status: BandStatus::Ok,
        position_um: 40_000,
        scanned_us: 1_000,
    };
    assert!(c.update(&r, 40_000, 1_000) > 0);
    // No new scan for longer than stale_us (20 ms).
    assert!(c.tick(15_000) > 0);
    assert_eq!(c.tick(22_000), 0);
    assert_eq!(c.state(), ControlState::Stopped(ControlFault::Stale));
}

/// Queues `messages` for the rig's module and hands them over in one receive, as one USB
/// transfer carrying many frames would; replies are discarded.
fn burst(rig: &mut Rig, messages: &[Message]) {
    let mut bytes = Vec::new();
    let mut buf = [0u8; 8192];
    for chunk in messages.chunks(meshtwin_firmware::host::WINDOW) {
        let mut host = Requester::new(RequesterConfig::default());
        for m in chunk {
            host.send(&[], *m, rig.now_us).unwrap();
        }
        let n = host.pop_tx(&mut buf);
        bytes.extend_from_slice(&buf[..n]);
    }
    rig.module.receive(USB_PORT, &bytes, rig.now_us);
    rig.service();
    while rig.module.pop_tx(USB_PORT, &mut buf) != 0 {}
}

#[test]
fn a_stop_behind_a_burst_of_configure_commands_still_stops_the_motor() {
    let mut rig = actuated_rig();
    let mut host = Requester::new(RequesterConfig::default());
    let t = Targets {
        mask: 0b1111,
        extension: [15_000; 4],
        timeout_ms: 5_000,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 100_000);
    assert!(rig.motor.iter().all(|&d| d != 0), "{:?}", rig.motor);
    let mut messages: Vec<Message> = (0..16)
        .map(|i| Message::Configure {
            key: ConfigKey::GainPerMille,
            value: 100 + i,
        })
        .collect();
    messages.push(Message::Stop);
    burst(&mut rig, &messages);
    assert_eq!(rig.module.control_states(), [ControlState::Idle; 4]);
    assert_eq!(rig.motor, [0; 4], "acknowledged stop left motors driving");
    let p = rig.position(3);
    rig.run_until(rig.now_us + 100_000);
    assert_eq!(rig.position(3), p, "band 3 moved after the stop");
}

#[test]
fn every_acknowledged_setting_of_a_burst_reaches_the_flash_page() {
    let mut rig = actuated_rig();
    let messages: Vec<Message> = (0..20)
        .map(|i| Message::Configure {
            key: ConfigKey::HelloPeriodMs,
            value: 100 + i,
        })
        .collect();
    burst(&mut rig, &messages);
    assert_eq!(rig.module.settings().hello_period_ms, 119);
    let stored = StoredState::from_page(rig.flash.as_ref().expect("no page written")).unwrap();
    assert_eq!(stored.settings.hello_period_ms, 119, "last write lost");
    assert_eq!(rig.module.stats().dropped, 0);
}
#[test]
fn an_extreme_calibration_offset_reads_and_drives_without_overflow() {
    let mut rig = actuated_rig();
    let mut host = Requester::new(RequesterConfig::default());
    for offset_um in [i32::MIN, i32::MAX] {
        for band in 0..4 {
            let set = Message::Calibrate(CalibrateOp::Set {
                band,
                cal: meshtwin_firmware::calibration::BandCalibration {
                    offset_um,
                    scale_ppm: 2_000_000,
                },
            });
            let reply = command(&mut rig, &mut host, set);
            assert!(matches!(reply, Message::Calibration { .. }), "{reply:?}");
        }
        let l = lengths(&mut rig, &mut host);
        assert_eq!(l.status, [BandStatus::Ok; 4]);
        // Saturated at the record's ends rather than wrapped.
        let end = if offset_um < 0 { 0xFFFE } else { 0 };
        assert_eq!((l.extension, l.length), ([end; 4], end), "{l:?}");
        let t = Targets {
            mask: 0b1111,
            extension: [15_000; 4],
            timeout_ms: 1_000,
        };
        command(&mut rig, &mut host, Message::SetTargets(t));
        rig.run_until(rig.now_us + 50_000);
        command(&mut rig, &mut host, Message::Stop);
    }
}

#[test]
fn zeroing_a_band_that_is_not_fitted_is_refused() {
    let cfg = ModuleConfig {
        id: 6,
        kind: ModuleKind::Sensing,
        bands: 0b0011,
    };
    let mut rig = Rig::new(cfg, 41_000.0, 2);
    rig.run_until(20_000);
    let mut host = Requester::new(RequesterConfig::default());
    let zero = |band| Message::Calibrate(CalibrateOp::ZeroAt { band, extension: 0 });
    assert_eq!(
        command(&mut rig, &mut host, zero(2)),
        Message::Nack {
            id: 6,
            command: mtype::CALIBRATE,
            code: NackCode::SensorFault
        }
    );
    assert!(rig.flash.is_none(), "nothing to store");
    // All fitted bands: 0 and 1 zeroed, 2 and 3 left alone.
    let Message::Calibration { bands, .. } = command(&mut rig, &mut host, zero(0xFF)) else {
        panic!()
    };
    assert_eq!(bands.map(|b| b.offset_um), [41_000, 41_000, 0, 0]);
}

#[test]
fn a_stalled_band_is_stopped_before_its_timeout() {
    let mut rig = actuated_rig();
    let mut host = Requester::new(RequesterConfig::default());
    let t = Targets {
        mask: 1,
        extension: [15_000, 0, 0, 0],
        timeout_ms: 20_000,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 200_000);
    assert_ne!(rig.motor[0], 0);
    let driving = control(&mut rig, &mut host);
    assert_eq!(driving.bands[0].state, ControlState::Driving);
    assert_eq!(driving.bands[0].target, 15_000);
    assert_ne!(driving.bands[0].duty, 0);
    assert_eq!(driving.faults().count(), 0);
    // The band jams where it is: the motor drives, the reading stays.
    let jammed = rig.position(0);
    rig.positions_um = [jammed; BANDS];
    rig.actuators = None;
    rig.run_until(rig.now_us + 3_000_000);
    assert_eq!(
        rig.module.control_states()[0],
        ControlState::Stopped(ControlFault::Stall)
    );
    assert_eq!(rig.motor[0], 0);
    // The computer learns why the motor stopped.
    let stopped = control(&mut rig, &mut host);
    assert_eq!(
        stopped.faults().collect::<Vec<_>>(),
        vec![(0, ControlFault::Stall)]
    );
    assert_eq!(
        (stopped.bands[0].target, stopped.bands[0].duty),
        (15_000, 0)
    );
    assert!(
        stopped.bands[1..]
            .iter()
            .all(|b| b.state == ControlState::Idle)
    );
}

#[test]
fn a_motor_that_drives_the_wrong_way_is_stopped_within_two_cells() {
    let mut rig = actuated_rig();
    rig.reversed[0] = true;
    let mut host = Requester::new(RequesterConfig::default());
    let start = rig.position(0);
    let t = Targets {
        mask: 1,
        extension: [15_000, 0, 0, 0],
        timeout_ms: 20_000,
    };
    command(&mut rig, &mut host, Message::SetTargets(t));
    rig.run_until(rig.now_us + 2_000_000);
    assert_eq!(
        rig.module.control_states()[0],
        ControlState::Stopped(ControlFault::WrongWay)
    );
    assert_eq!(rig.motor[0], 0);
    assert_eq!(
        control(&mut rig, &mut host).faults().collect::<Vec<_>>(),
        vec![(0, ControlFault::WrongWay)]
    );
    assert!(
        start - rig.position(0) < 8_000.0,
        "ran {} um the wrong way",
        start - rig.position(0)
    );
}
