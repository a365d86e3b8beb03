//! The packets shown in `docs/protocol.md`, by name, so a test can check the document.

use std::vec::Vec;

use crate::calibration::BandCalibration;
use crate::control::{ControlFault, ControlState};
use crate::packet::*;

fn hops(p: &[u8]) -> Hops {
    Hops::from_slice(p).unwrap_or_default()
}

/// Every documented example: (name used in the document, packet).
pub fn documented() -> Vec<(&'static str, Packet)> {
    let id = 0xE660_5838_1B2F_4A21_u64;
    let far = 0xE660_5838_1B2F_0007_u64;
    let lengths = Lengths {
        status: [
            BandStatus::Ok,
            BandStatus::Ok,
            BandStatus::Ok,
            BandStatus::Floating,
        ],
        extension: [5101, 4301, 1501, 0],
        length: 30_001,
        bend: [160, BEND_UNKNOWN],
    };
    let mut raw = RawAdc::default();
    raw.counts[0] = [1311, 1311, 0, 4095];
    let mut batch = heapless::Vec::new();
    let _ = batch.push(Record {
        id,
        data: RecordData::Lengths(lengths),
    });
    let _ = batch.push(Record {
        id: far,
        data: RecordData::Lengths(Lengths {
            status: [BandStatus::Ok; 4],
            extension: [3001, 3001, 3001, 3001],
            length: 28_002,
            bend: [0, 0],
        }),
    });
    let routed = |tag, hop, route: &[u8], ret: &[u8], message| {
        Packet::Routed(Routed {
            tag,
            hop,
            route: hops(route),
            ret: hops(ret),
            message,
        })
    };
    let mut table = NeighbourTable::default();
    table.ports[0] = Some(Neighbour { id: far, port: 3 });
    table.ports[2] = Some(Neighbour {
        id: 0xE660_5838_1B2F_0008,
        port: 1,
    });
    std::vec![
        (
            "hello",
            Packet::Hello(Hello {
                id,
                port: 2,
                answer: false,
            }),
        ),
        (
            "identify-request",
            routed(7, 0, &[1, 0], &[], Message::Identify)
        ),
        (
            "identify-request-at-target",
            routed(7, 2, &[1, 0], &[4, 3, 2], Message::Identify)
        ),
        (
            "identity-reply",
            routed(
                7,
                1,
                &[2, 3, 4],
                &[],
                Message::Reply(Record {
                    id,
                    data: RecordData::Identity(Identity {
                        kind: ModuleKind::Sensing,
                        firmware: [0, 1],
                        bands: 0x0F,
                        uptime_ms: 93_750,
                    }),
                }),
            ),
        ),
        (
            "identity-reply-at-computer",
            routed(
                7,
                3,
                &[2, 3, 4],
                &[0, 1],
                Message::Reply(Record {
                    id,
                    data: RecordData::Identity(Identity {
                        kind: ModuleKind::Sensing,
                        firmware: [0, 1],
                        bands: 0x0F,
                        uptime_ms: 93_750,
                    }),
                }),
            )
        ),
        (
            "list-neighbours-request",
            routed(8, 0, &[1], &[], Message::ListNeighbours)
        ),
        (
            "neighbours-reply",
            routed(
                8,
                2,
                &[0, 4],
                &[2],
                Message::Reply(Record {
                    id,
                    data: RecordData::Neighbours(table),
                })
            ),
        ),
        (
            "read-lengths-request",
            routed(9, 0, &[], &[], Message::ReadLengths)
        ),
        (
            "lengths-reply",
            routed(
                9,
                1,
                &[4],
                &[],
                Message::Reply(Record {
                    id,
                    data: RecordData::Lengths(lengths),
                })
            ),
        ),
        (
            "read-raw-request",
            routed(10, 0, &[], &[], Message::ReadRaw)
        ),
        (
            "raw-reply",
            routed(
                10,
                1,
                &[4],
                &[],
                Message::Reply(Record {
                    id,
                    data: RecordData::Raw(raw),
                })
            ),
        ),
        (
            "calibrate-zero-request",
            routed(
                11,
                0,
                &[2],
                &[],
                Message::Calibrate(CalibrateOp::ZeroAt {
                    band: 0xFF,
                    extension: 0,
                })
            ),
        ),
        (
            "calibrate-set-request",
            routed(
                12,
                0,
                &[2],
                &[],
                Message::Calibrate(CalibrateOp::Set {
                    band: 1,
                    cal: BandCalibration {
                        offset_um: 1500,
                        scale_ppm: 1_002_000,
                    },
                })
            ),
        ),
        (
            "calibration-reply",
            routed(
                12,
                1,
                &[2, 4],
                &[],
                Message::Calibration {
                    id,
                    bands: [
                        BandCalibration::default(),
                        BandCalibration {
                            offset_um: 1500,
                            scale_ppm: 1_002_000,
                        },
                        BandCalibration::default(),
                        BandCalibration::default(),
                    ],
                }
            ),
        ),
        (
            "set-targets-request",
            routed(
                13,
                0,
                &[3],
                &[],
                Message::SetTargets(Targets {
                    mask: 0x05,
                    extension: [12_000, 0, 8_000, 0],
                    timeout_ms: 5_000,
                })
            ),
        ),
        (
            "configure-request",
            routed(
                14,
                0,
                &[3],
                &[],
                Message::Configure {
                    key: ConfigKey::Oversample,
                    value: 7,
                }
            ),
        ),
        (
            "ack-reply",
            routed(
                14,
                1,
                &[1, 4],
                &[],
                Message::Ack {
                    id,
                    command: mtype::CONFIGURE,
                }
            )
        ),
        ("stop-request", routed(15, 0, &[3], &[], Message::Stop)),
        (
            "read-calibration-request",
            routed(16, 0, &[], &[], Message::ReadCalibration)
        ),
        (
            "read-control-request",
            routed(18, 0, &[3], &[], Message::ReadControl)
        ),
        (
            "control-reply",
            routed(
                18,
                1,
                &[1, 4],
                &[],
                Message::Reply(Record {
                    id,
                    data: RecordData::Control(ControlStatus {
                        bands: [
                            BandControl {
                                state: ControlState::Driving,
                                target: 12_000,
                                duty: -350,
                            },
                            BandControl {
                                state: ControlState::Holding,
                                target: 12_000,
                                duty: 0,
                            },
                            BandControl {
                                state: ControlState::Stopped(ControlFault::Stall),
                                target: 8_000,
                                duty: 0,
                            },
                            BandControl {
                                state: ControlState::Idle,
                                target: 0,
                                duty: 0,
                            },
                        ],
                    }),
                })
            ),
        ),
        (
            "nack-reply",
            routed(
                13,
                1,
                &[1, 4],
                &[],
                Message::Nack {
                    id,
                    command: mtype::SET_TARGETS,
                    code: NackCode::NotActuated,
                }
            )
        ),
        (
            "route-error-reply",
            routed(
                17,
                1,
                &[0, 4],
                &[],
                Message::RouteError {
                    id,
                    hop: 1,
                    port: 2,
                    code: RouteErrorCode::NoLink,
                }
            )
        ),
        (
            "sweep-request",
            Packet::SweepRequest(SweepRequest {
                sweep: 3,
                query: Query::Lengths,
                depth: 0,
                budget_us: 100_000,
                margin_us: 2_000,
            }),
        ),
        (
            "sweep-reply",
            Packet::SweepReply(SweepReply {
                sweep: 3,
                query: Query::Lengths,
                flags: sweep_flags::LAST,
                records: batch,
            }),
        ),
        (
            "sweep-decline",
            Packet::SweepReply(SweepReply {
                sweep: 3,
                query: Query::Lengths,
                flags: sweep_flags::DECLINE | sweep_flags::LAST,
                records: heapless::Vec::new(),
            }),
        ),
    ]
}
