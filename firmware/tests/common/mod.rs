//! Shared test helpers: packet strategies and an instant-delivery mesh harness.
#![allow(dead_code)]

use std::collections::HashMap;

use meshtwin_firmware::host::{Event, Requester, RequesterConfig};
use meshtwin_firmware::packet::*;
use meshtwin_firmware::{Action, Module, ModuleConfig};
use proptest::prelude::*;

pub fn hops_strategy(max: usize) -> impl Strategy<Value = Hops> {
    proptest::collection::vec(0u8..=4, 0..max).prop_map(|v| Hops::from_slice(&v).unwrap())
}

fn lengths_strategy() -> impl Strategy<Value = Lengths> {
    (
        any::<u8>(),
        any::<[u16; 4]>(),
        any::<u16>(),
        any::<[i16; 2]>(),
    )
        .prop_map(|(s, e, l, b)| {
            let st = |v: u8| match v & 3 {
                0 => BandStatus::Ok,
                1 => BandStatus::Floating,
                2 => BandStatus::Inconsistent,
                _ => BandStatus::NoReading,
            };
            Lengths {
                status: [st(s), st(s >> 2), st(s >> 4), st(s >> 6)],
                extension: e,
                length: l,
                bend: b,
            }
        })
}

fn band_control_strategy() -> impl Strategy<Value = BandControl> {
    use meshtwin_firmware::control::ControlState;
    // Every state byte the wire has; a duty only while driving.
    (
        prop_oneof![Just(0u8), Just(1), Just(2), 0x10u8..=0x15],
        any::<u16>(),
        -1000i16..=1000,
    )
        .prop_map(|(code, target, duty)| {
            let state = BandControl::state_of_code(code).unwrap();
            BandControl {
                state,
                target,
                duty: if state == ControlState::Driving {
                    duty
                } else {
                    0
                },
            }
        })
}

pub fn record_strategy(q: Query) -> BoxedStrategy<Record> {
    let data: BoxedStrategy<RecordData> = match q {
        Query::Identity => (any::<bool>(), any::<[u8; 2]>(), 0u8..16, any::<u32>())
            .prop_map(|(a, f, b, u)| {
                RecordData::Identity(Identity {
                    kind: if a {
                        ModuleKind::Actuated
                    } else {
                        ModuleKind::Sensing
                    },
                    firmware: f,
                    bands: b,
                    uptime_ms: u,
                })
            })
            .boxed(),
        Query::Neighbours => {
            proptest::collection::vec(proptest::option::of((any::<u64>(), 0u8..4)), 4)
                .prop_map(|v| {
                    let mut t = NeighbourTable::default();
                    for (i, n) in v.into_iter().enumerate() {
                        t.ports[i] = n.map(|(id, port)| Neighbour { id, port });
                    }
                    RecordData::Neighbours(t)
                })
                .boxed()
        }
        Query::Lengths => lengths_strategy().prop_map(RecordData::Lengths).boxed(),
        Query::Raw => any::<[[u16; 4]; 4]>()
            .prop_map(|c| {
                RecordData::Raw(RawAdc {
                    counts: c.map(|b| b.map(|x| x & 0x0FFF)),
                })
            })
            .boxed(),
        Query::Control => proptest::array::uniform4(band_control_strategy())
            .prop_map(|bands| RecordData::Control(ControlStatus { bands }))
            .boxed(),
    };
    (any::<u64>(), data)
        .prop_map(|(id, data)| Record { id, data })
        .boxed()
}

fn query_strategy() -> impl Strategy<Value = Query> {
    prop_oneof![
        Just(Query::Identity),
        Just(Query::Neighbours),
        Just(Query::Lengths),
        Just(Query::Raw),
        Just(Query::Control)
    ]
}

pub fn message_strategy() -> impl Strategy<Value = Message> {
    use meshtwin_firmware::calibration::BandCalibration;
    prop_oneof![
        Just(Message::Identify),
        Just(Message::ListNeighbours),
        Just(Message::ReadLengths),
        Just(Message::ReadRaw),
        Just(Message::Stop),
        Just(Message::ReadCalibration),
        Just(Message::ReadControl),
        (prop_oneof![0u8..4, Just(0xFF)], any::<u16>()).prop_map(|(band, extension)| {
            Message::Calibrate(CalibrateOp::ZeroAt { band, extension })
        }),
        (0u8..4, any::<i32>(), any::<u32>()).prop_map(|(band, o, s)| Message::Calibrate(
            CalibrateOp::Set {
                band,
                cal: BandCalibration {
                    offset_um: o,
                    scale_ppm: s
                }
            }
        )),
        Just(Message::Calibrate(CalibrateOp::Reset)),
        (0u8..16, any::<[u16; 4]>(), any::<u16>()).prop_map(|(mask, mut e, timeout_ms)| {
            for (i, x) in e.iter_mut().enumerate() {
                if mask & (1 << i) == 0 {
                    *x = 0;
                }
            }
            Message::SetTargets(Targets {
                mask,
                extension: e,
                timeout_ms,
            })
        }),
        (1u8..=7, any::<u32>()).prop_map(|(k, value)| {
            let key = meshtwin_firmware::config::Settings::KEYS[k as usize - 1];
            Message::Configure { key, value }
        }),
        query_strategy()
            .prop_flat_map(record_strategy)
            .prop_map(Message::Reply),
        (any::<u64>(), any::<[(i32, u32); 4]>()).prop_map(|(id, b)| Message::Calibration {
            id,
            bands: b.map(|(o, s)| BandCalibration {
                offset_um: o,
                scale_ppm: s
            }),
        }),
        (any::<u64>(), 1u8..=10).prop_map(|(id, command)| Message::Ack { id, command }),
        (any::<u64>(), 1u8..=10, 1u8..=3).prop_map(|(id, command, c)| Message::Nack {
            id,
            command,
            code: [
                NackCode::NotActuated,
                NackCode::BadArgument,
                NackCode::SensorFault
            ][c as usize - 1],
        }),
        (any::<u64>(), any::<u8>(), 0u8..=4, any::<bool>()).prop_map(|(id, hop, port, c)| {
            Message::RouteError {
                id,
                hop,
                port,
                code: if c {
                    RouteErrorCode::NoLink
                } else {
                    RouteErrorCode::HopLimit
                },
            }
        }),
    ]
}

pub fn packet_strategy() -> impl Strategy<Value = Packet> {
    prop_oneof![
        (any::<u64>(), 0u8..4, any::<bool>()).prop_map(|(id, port, answer)| Packet::Hello(Hello {
            id,
            port,
            answer
        })),
        (
            any::<u16>(),
            query_strategy(),
            any::<u8>(),
            any::<u32>(),
            any::<u16>()
        )
            .prop_map(
                |(sweep, query, depth, budget_us, margin_us)| Packet::SweepRequest(SweepRequest {
                    sweep,
                    query,
                    depth,
                    budget_us,
                    margin_us
                })
            ),
        query_strategy().prop_flat_map(|q| {
            let n = q.records_per_frame();
            (
                any::<u16>(),
                prop_oneof![Just(0u8), Just(1), Just(4), Just(5)],
                proptest::collection::vec(record_strategy(q), 0..=n),
            )
                .prop_map(move |(sweep, flags, recs)| {
                    Packet::SweepReply(SweepReply {
                        sweep,
                        query: q,
                        flags,
                        records: heapless::Vec::from_slice(&recs).unwrap(),
                    })
                })
        }),
        (
            any::<u16>(),
            hops_strategy(40),
            hops_strategy(40),
            message_strategy()
        )
            .prop_flat_map(|(tag, route, ret, message)| {
                let n = route.len() as u8;
                (0..=n).prop_map(move |hop| {
                    Packet::Routed(Routed {
                        tag,
                        hop,
                        route: route.clone(),
                        ret: ret.clone(),
                        message,
                    })
                })
            }),
    ]
}

/// A cable: (module, port) to (module, port).
pub type Cable = ((usize, u8), (usize, u8));

/// A mesh whose links deliver bytes instantly; time moves only when asked.
pub struct InstantMesh {
    pub modules: Vec<Module>,
    pub links: HashMap<(usize, u8), (usize, u8)>,
    pub relay: usize,
    pub host: Requester,
    pub events: Vec<Event>,
    pub now_us: u64,
}

impl InstantMesh {
    /// `links` lists each cable once as ((module, port), (module, port)).
    pub fn new(ids: &[u64], cables: &[Cable], relay: usize) -> Self {
        let modules = ids
            .iter()
            .map(|&id| {
                Module::new(
                    ModuleConfig {
                        id,
                        kind: ModuleKind::Sensing,
                        bands: 0x0F,
                    },
                    None,
                    0,
                )
            })
            .collect();
        let mut links = HashMap::new();
        for &(a, b) in cables {
            links.insert(a, b);
            links.insert(b, a);
        }
        let mut m = Self {
            modules,
            links,
            relay,
            host: Requester::new(RequesterConfig::default()),
            events: Vec::new(),
            now_us: 0,
        };
        // Two rounds of hellos: every module learns every neighbour.
        m.settle();
        m.advance(1_000);
        m
    }

    /// Delivers everything until no module has output, at the current time.
    pub fn settle(&mut self) {
        let mut buf = [0u8; 4096];
        loop {
            let mut progress = false;
            let n = self.host.pop_tx(&mut buf);
            if n > 0 {
                progress = true;
                self.modules[self.relay].receive(USB_PORT, &buf[..n], self.now_us);
            }
            for i in 0..self.modules.len() {
                while let Some(a) = self.modules[i].poll(self.now_us) {
                    if a == Action::SampleAdc {
                        // Heads at 41 mm on every band.
                        self.modules[i].adc_sample(819, 655);
                    }
                }
                for port in 0..PORT_COUNT as u8 {
                    let n = self.modules[i].pop_tx(port, &mut buf);
                    if n == 0 {
                        continue;
                    }
                    progress = true;
                    if port == USB_PORT {
                        if i == self.relay {
                            for &b in &buf[..n] {
                                if let Some(e) = self.host.receive_byte(b, self.now_us) {
                                    self.events.push(e);
                                }
                            }
                        }
                    } else if let Some(&(j, q)) = self.links.get(&(i, port)) {
                        self.modules[j].receive(q, &buf[..n], self.now_us);
                    }
                }
            }
            while let Some(e) = self.host.poll(self.now_us) {
                self.events.push(e);
            }
            if !progress {
                break;
            }
        }
    }

    /// Moves time forward by `dt_us`, settling at each module deadline on the way.
    pub fn advance(&mut self, dt_us: u64) {
        let end = self.now_us + dt_us;
        while self.now_us < end {
            let next = self
                .modules
                .iter()
                .map(|m| m.next_deadline_us())
                .min()
                .unwrap_or(end)
                .max(self.now_us + 1)
                .min(end);
            self.now_us = next;
            self.settle();
        }
    }
}
