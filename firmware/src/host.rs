//! The computer's side of the link (sans-I/O): a [`Requester`] that tags commands, matches
//! replies, retries on timeout and follows sweeps; with `std`, the topology map built from
//! neighbour records, and a polled breadth-first [`Enumerator`] as in the paper.

use heapless::Deque;

use crate::frame::{FrameDecoder, encode_frame};
use crate::packet::*;
use crate::wire::DecodeError;

/// Commands in flight at once.
pub const WINDOW: usize = 16;
/// Bytes of output buffered toward the relay.
pub const HOST_TX_CAPACITY: usize = 8 * 1024;

/// Timeouts and retries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RequesterConfig {
    /// Time to wait for a reply before resending, microseconds.
    pub timeout_us: u64,
    /// Resends before a command is reported failed.
    pub retries: u8,
    /// Time after a sweep's budget before it is reported timed out, microseconds.
    pub sweep_slack_us: u64,
}

impl Default for RequesterConfig {
    fn default() -> Self {
        Self {
            timeout_us: 200_000,
            retries: 2,
            sweep_slack_us: 50_000,
        }
    }
}

/// Why a command could not be queued.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    /// [`WINDOW`] commands are already in flight.
    #[error("{WINDOW} commands already in flight")]
    WindowFull,
    /// The route has more than [`MAX_ROUTE`] hops (no answer could come back) or names a port
    /// other than a UART port 0..=3 (port 4, USB, leads only back to the computer).
    #[error("route is longer than {MAX_ROUTE} hops or names a port other than 0..=3")]
    BadRoute,
    /// The message is a reply, not a command.
    #[error("message type {0:#04x} is not a command")]
    NotACommand(u8),
    /// The output buffer toward the relay is full.
    #[error("output buffer toward the relay is full")]
    Busy,
}

/// Something the requester observed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A reply to a command.
    Reply {
        /// Tag returned by [`Requester::send`].
        tag: u16,
        /// Route the command took.
        route: Hops,
        /// The reply (a record, ack, nack, calibration or route error).
        message: Message,
    },
    /// A command got no reply after all retries.
    Failed {
        /// Tag returned by [`Requester::send`].
        tag: u16,
        /// Route the command took.
        route: Hops,
    },
    /// Records of the running sweep; the last batch has [`sweep_flags::LAST`]. A decline from
    /// the relay (it joined a sweep of that number recently, e.g. before this program
    /// restarted) reads nothing: it comes as the last batch with [`sweep_flags::DECLINE`] and
    /// [`sweep_flags::INCOMPLETE`], so it never looks like a complete sweep.
    SweepBatch(SweepReply),
    /// The running sweep did not finish in its budget plus slack.
    SweepTimedOut {
        /// Sweep number.
        sweep: u16,
    },
    /// A frame from the relay did not decode.
    Rejected(DecodeError),
    /// A valid frame that answers nothing in flight (a late duplicate, or a sweep reply of
    /// another query than the running sweep's).
    Stray(Packet),
}

#[derive(Debug, Clone)]
struct Pending {
    tag: u16,
    route: Hops,
    message: Message,
    due_us: u64,
    attempts: u8,
}

/// Sends commands through the relay and matches replies.
pub struct Requester {
    config: RequesterConfig,
    next_tag: u16,
    next_sweep: u16,
    pending: heapless::Vec<Pending, WINDOW>,
    sweep: Option<(u16, Query, u64)>,
    tx: Deque<u8, HOST_TX_CAPACITY>,
    rx: FrameDecoder,
}

impl Requester {
    /// A requester with no command in flight; its first sweep is number 1.
    pub fn new(config: RequesterConfig) -> Self {
        Self::with_first_sweep(config, 1)
    }

    /// A requester whose first sweep is number `first`. Modules decline a sweep number they
    /// joined in the last second or so (`docs/protocol.md`, section 7): a program that
    /// restarts and numbers from 1 again would find its first sweeps declined, so a host
    /// with a clock starts somewhere else each run (the bridge: its clock's milliseconds).
    pub fn with_first_sweep(config: RequesterConfig, first: u16) -> Self {
        Self {
            config,
            next_tag: 1,
            next_sweep: first,
            pending: heapless::Vec::new(),
            sweep: None,
            tx: Deque::new(),
            rx: FrameDecoder::new(),
        }
    }

    /// Commands awaiting a reply.
    pub fn in_flight(&self) -> usize {
        self.pending.len()
    }

    /// Whether a sweep is running.
    pub fn sweeping(&self) -> bool {
        self.sweep.is_some()
    }

    fn queue(&mut self, p: &Packet) -> Result<(), RequestError> {
        let f = encode_frame(p);
        if self.tx.capacity() - self.tx.len() < f.len() {
            return Err(RequestError::Busy);
        }
        for b in f {
            let _ = self.tx.push_back(b);
        }
        Ok(())
    }

    fn command_packet(tag: u16, route: &Hops, message: Message) -> Packet {
        Packet::Routed(Routed {
            tag,
            hop: 0,
            route: route.clone(),
            ret: Hops::new(),
            message,
        })
    }

    /// Queues `message` for the module at `route` (out-ports from the relay; empty = the relay).
    pub fn send(
        &mut self,
        route: &[u8],
        message: Message,
        now_us: u64,
    ) -> Result<u16, RequestError> {
        if !message.is_request() {
            return Err(RequestError::NotACommand(message.type_byte()));
        }
        if self.pending.is_full() {
            return Err(RequestError::WindowFull);
        }
        if route.len() > MAX_ROUTE {
            return Err(RequestError::BadRoute);
        }
        let hops = Hops::from_slice(route).map_err(|_| RequestError::BadRoute)?;
        if hops.iter().any(|&p| p as usize >= UART_PORTS) {
            return Err(RequestError::BadRoute);
        }
        let tag = self.next_tag;
        self.next_tag = self.next_tag.wrapping_add(1).max(1);
        self.queue(&Self::command_packet(tag, &hops, message))?;
        let _ = self.pending.push(Pending {
            tag,
            route: hops,
            message,
            due_us: now_us + self.config.timeout_us,
            attempts: 1,
        });
        Ok(tag)
    }

    /// Starts a sweep; returns its number. A running sweep is abandoned.
    pub fn sweep(
        &mut self,
        query: Query,
        budget_us: u32,
        margin_us: u16,
        now_us: u64,
    ) -> Result<u16, RequestError> {
        let sweep = self.next_sweep;
        self.queue(&Packet::SweepRequest(SweepRequest {
            sweep,
            query,
            depth: 0,
            budget_us,
            margin_us,
        }))?;
        self.next_sweep = self.next_sweep.wrapping_add(1);
        self.sweep = Some((
            sweep,
            query,
            now_us + budget_us as u64 + self.config.sweep_slack_us,
        ));
        Ok(sweep)
    }

    /// Moves bytes to write to the relay into `out`; returns how many.
    pub fn pop_tx(&mut self, out: &mut [u8]) -> usize {
        let mut n = 0;
        while n < out.len() {
            let Some(b) = self.tx.pop_front() else { break };
            out[n] = b;
            n += 1;
        }
        n
    }

    /// Feeds one byte read from the relay.
    pub fn receive_byte(&mut self, byte: u8, _now_us: u64) -> Option<Event> {
        let p = match self.rx.push(byte)? {
            Ok(p) => p,
            Err(e) => return Some(Event::Rejected(e)),
        };
        match p {
            Packet::Routed(r) if !r.message.is_request() && r.hop as usize == r.route.len() => {
                match self.pending.iter().position(|q| q.tag == r.tag) {
                    Some(i) => {
                        let q = self.pending.swap_remove(i);
                        Some(Event::Reply {
                            tag: q.tag,
                            route: q.route,
                            message: r.message,
                        })
                    }
                    None => Some(Event::Stray(Packet::Routed(r))),
                }
            }
            // A reply of another query is no answer to this sweep, whatever its number (the
            // modules drop one too: `DropReason::StraySweepReply`).
            Packet::SweepReply(mut s)
                if self
                    .sweep
                    .is_some_and(|(n, q, _)| n == s.sweep && q == s.query) =>
            {
                if s.flags & sweep_flags::LAST != 0 {
                    self.sweep = None;
                }
                if s.flags & sweep_flags::DECLINE != 0 {
                    s.flags |= sweep_flags::INCOMPLETE;
                }
                Some(Event::SweepBatch(s))
            }
            other => Some(Event::Stray(other)),
        }
    }

    /// Handles timeouts (resending or failing commands); call until `None`.
    pub fn poll(&mut self, now_us: u64) -> Option<Event> {
        if let Some((sweep, _, due)) = self.sweep
            && now_us >= due
        {
            self.sweep = None;
            return Some(Event::SweepTimedOut { sweep });
        }
        // Each turn moves one due command's time past `now_us` (at least 1 us on, whatever
        // the timeout), so this ends after at most WINDOW turns.
        loop {
            let i = self.pending.iter().position(|q| now_us >= q.due_us)?;
            if self.pending[i].attempts > self.config.retries {
                let q = self.pending.swap_remove(i);
                return Some(Event::Failed {
                    tag: q.tag,
                    route: q.route,
                });
            }
            let q = &self.pending[i];
            let p = Self::command_packet(q.tag, &q.route, q.message);
            if self.queue(&p).is_ok() {
                let q = &mut self.pending[i];
                q.attempts += 1;
                q.due_us = now_us + self.config.timeout_us.max(1);
            } else {
                // Output full: try again a quarter timeout later, not counted as an attempt.
                self.pending[i].due_us = now_us + (self.config.timeout_us / 4).max(1);
            }
        }
    }

    /// Earliest time [`Requester::poll`] has work, if any.
    pub fn next_deadline_us(&self) -> Option<u64> {
        let a = self.pending.iter().map(|q| q.due_us).min();
        let b = self.sweep.map(|(_, _, d)| d);
        match (a, b) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

#[cfg(feature = "std")]
pub use map::{Enumerator, MapProblem, MappedModule, MeshMap};

#[cfg(feature = "std")]
mod map {
    use std::collections::{BTreeMap, BTreeSet, VecDeque};
    use std::vec::Vec;

    use crate::packet::{Hops, MAX_ROUTE, Neighbour, NeighbourTable};

    /// One module as seen from the relay.
    #[derive(Debug, Clone, PartialEq, Eq)]
    pub struct MappedModule {
        /// Out-ports from the relay to this module (breadth-first tree).
        pub route: Hops,
        /// Hops from the relay.
        pub depth: usize,
        /// Parent in the breadth-first tree (None for the relay).
        pub parent: Option<u64>,
        /// The module's neighbour table.
        pub neighbours: NeighbourTable,
    }

    /// Something the neighbour tables a map was built from say that does not fit together.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
    pub enum MapProblem {
        /// A module's table names a neighbour on one of its ports, but that neighbour's table
        /// has something else (or nothing) on the far port: a stale table, a neighbour lying
        /// about its port, or two modules with one ID.
        #[error(
            "module {near_id:#018x} port {near_port} lists module {far_id:#018x} port {far_port}, whose table has {far_says:?} there",
            near_id = near.0, near_port = near.1, far_id = far.0, far_port = far.1
        )]
        OneSided {
            /// Module and port whose table makes the claim.
            near: (u64, u8),
            /// Module and port it names.
            far: (u64, u8),
            /// What the far module's table has on that port.
            far_says: Option<Neighbour>,
        },
        /// A module the map reaches sent no table: whatever lies beyond it is not mapped (for
        /// the relay: nothing is).
        #[error("module {id:#018x} is reached but sent no neighbour table")]
        NoTable {
            /// Module ID.
            id: u64,
        },
        /// A table from a module the map does not reach from the relay: a part of the mesh cut
        /// off, or a module that is not in it.
        #[error("module {id:#018x} sent a neighbour table but is not reached from the relay")]
        Unreached {
            /// Module ID.
            id: u64,
        },
    }

    /// The mesh topology the computer built from neighbour tables.
    #[derive(Debug, Clone, PartialEq, Eq, Default)]
    pub struct MeshMap {
        /// The relay's ID.
        pub relay: u64,
        /// Every module reached, by ID.
        pub modules: BTreeMap<u64, MappedModule>,
    }

    impl MeshMap {
        /// Breadth-first from `relay` over the tables; modules without a table are reached
        /// (routed to) but not expanded.
        pub fn build(relay: u64, tables: &BTreeMap<u64, NeighbourTable>) -> Self {
            let mut map = MeshMap {
                relay,
                modules: BTreeMap::new(),
            };
            let mut queue = VecDeque::new();
            map.modules.insert(
                relay,
                MappedModule {
                    route: Hops::new(),
                    depth: 0,
                    parent: None,
                    neighbours: tables.get(&relay).copied().unwrap_or_default(),
                },
            );
            queue.push_back(relay);
            while let Some(id) = queue.pop_front() {
                let me = map.modules[&id].clone();
                for (port, n) in me.neighbours.ports.iter().enumerate() {
                    let Some(n) = n else { continue };
                    if map.modules.contains_key(&n.id) {
                        continue;
                    }
                    let mut route = me.route.clone();
                    // Beyond MAX_ROUTE a module could not answer.
                    if route.len() >= MAX_ROUTE || route.push(port as u8).is_err() {
                        continue;
                    }
                    map.modules.insert(
                        n.id,
                        MappedModule {
                            route,
                            depth: me.depth + 1,
                            parent: Some(id),
                            neighbours: tables.get(&n.id).copied().unwrap_or_default(),
                        },
                    );
                    queue.push_back(n.id);
                }
            }
            map
        }

        /// What in `tables` (those the map was built from) does not fit together: the relay's
        /// missing table first, then per module in ID order a missing table and the ports
        /// whose far module's table disagrees, then tables of modules not reached. Empty when
        /// every link is listed the same from both ends and every table is used.
        pub fn problems(&self, tables: &BTreeMap<u64, NeighbourTable>) -> Vec<MapProblem> {
            let mut out = Vec::new();
            if !tables.contains_key(&self.relay) {
                out.push(MapProblem::NoTable { id: self.relay });
            }
            for (&id, m) in &self.modules {
                if !tables.contains_key(&id) {
                    if id != self.relay {
                        out.push(MapProblem::NoTable { id });
                    }
                    continue;
                }
                for (port, n) in m.neighbours.ports.iter().enumerate() {
                    let Some(n) = n else { continue };
                    let Some(far) = tables.get(&n.id) else {
                        continue;
                    };
                    let far_says = far.ports.get(n.port as usize).copied().flatten();
                    let back = Neighbour {
                        id,
                        port: port as u8,
                    };
                    if far_says != Some(back) {
                        out.push(MapProblem::OneSided {
                            near: (id, port as u8),
                            far: (n.id, n.port),
                            far_says,
                        });
                    }
                }
            }
            for &id in tables.keys() {
                if !self.modules.contains_key(&id) {
                    out.push(MapProblem::Unreached { id });
                }
            }
            out
        }

        /// Links (module, port) -> (module, port), each listed from both ends.
        pub fn links(&self) -> Vec<((u64, u8), (u64, u8))> {
            let mut v = Vec::new();
            for (id, m) in &self.modules {
                for (p, n) in m.neighbours.ports.iter().enumerate() {
                    if let Some(n) = n {
                        v.push(((*id, p as u8), (n.id, n.port)));
                    }
                }
            }
            v
        }
    }

    /// Breadth-first enumeration by polling (the paper's method): ask the relay for its
    /// neighbours, then each newly found module, one route at a time.
    #[derive(Debug, Clone, Default)]
    pub struct Enumerator {
        queue: VecDeque<Hops>,
        tables: BTreeMap<u64, NeighbourTable>,
        relay: Option<u64>,
        failed: Vec<Hops>,
        seen: BTreeSet<u64>,
        started: bool,
    }

    impl Enumerator {
        /// A fresh enumeration.
        pub fn new() -> Self {
            Self::default()
        }

        /// The next route to send list-neighbours to, if any.
        pub fn next_route(&mut self) -> Option<Hops> {
            if !self.started {
                self.started = true;
                return Some(Hops::new());
            }
            self.queue.pop_front()
        }

        /// Takes the neighbour table of the module at `route`.
        pub fn on_table(&mut self, route: &Hops, id: u64, table: NeighbourTable) {
            if route.is_empty() {
                self.relay = Some(id);
            }
            if self.tables.insert(id, table).is_some() {
                return;
            }
            self.seen.insert(id);
            for (port, n) in table.ports.iter().enumerate() {
                let Some(n) = n else { continue };
                if !self.seen.insert(n.id) {
                    continue;
                }
                let mut r = route.clone();
                if r.len() < MAX_ROUTE && r.push(port as u8).is_ok() {
                    self.queue.push_back(r);
                }
            }
        }

        /// Records that the module at `route` did not answer.
        pub fn on_failed(&mut self, route: Hops) {
            self.failed.push(route);
        }

        /// True when no route is left to ask.
        pub fn done(&self) -> bool {
            self.started && self.queue.is_empty()
        }

        /// Routes that did not answer.
        pub fn failed(&self) -> &[Hops] {
            &self.failed
        }

        /// The map, breadth-first from the relay.
        pub fn map(&self) -> MeshMap {
            MeshMap::build(self.relay.unwrap_or(0), &self.tables)
        }
    }
}
