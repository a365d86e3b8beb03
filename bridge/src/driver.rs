//! The thin driver: the firmware crate's sans-I/O [`Requester`] and [`Enumerator`] run over a
//! [`Link`] on the wall clock, giving a mesh map and then one [`Frame`] per sweep.

use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

use meshtwin::{Frame, Sensors};
use meshtwin_firmware::host::{
    Enumerator, Event, MapProblem, MeshMap, RequestError, Requester, RequesterConfig,
};
use meshtwin_firmware::packet::{
    ControlStatus, Hops, Lengths, Message, NeighbourTable, Query, Record, RecordData, Targets,
    mtype, sweep_flags,
};

use crate::link::{Link, LinkEvent};
use crate::reading::{reading_from_lengths, reversed_reading};

/// What can stop the bridge.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// Reading from or writing to the link failed.
    #[error("link: {0}")]
    Link(#[from] std::io::Error),
    /// The relay did not answer identify (empty route) after all retries.
    #[error("the relay did not answer identify after {0} attempts")]
    NoRelay(u32),
    /// The requester refused a command or sweep.
    #[error("requester: {0}")]
    Request(#[from] RequestError),
}

/// Driver settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BridgeConfig {
    /// Timeouts and retries of the requester.
    pub requester: RequesterConfig,
    /// Times the relay is asked to identify itself before [`Bridge::connect`] gives up.
    pub connect_attempts: u32,
    /// Sweep budget, microseconds; `None` = eight times the time the records of all modules
    /// take over one link at `baud`, at least 200 ms (as the firmware's read benchmark).
    pub budget_us: Option<u32>,
    /// Sweep margin, microseconds (each tree level takes this much off its children's budget).
    pub margin_us: u16,
    /// UART rate of the mesh, for the default budget.
    pub baud: u32,
    /// Time between health checks, microseconds (`None`: never; a time past the clock's
    /// range, up to `u64::MAX`, is as good as never). A check asks the relay for
    /// its identity (a reset shows as its uptime going back) and runs one neighbours sweep (a
    /// cable change shows as a different table). A frame with more modules missing than the
    /// one before (by a quarter of the order, at least two), or a sweep that timed out,
    /// brings the next check forward to
    /// [`CHECK_SOON_US`] after the last one. Checks run between frames, never inside one.
    pub check_interval_us: Option<u64>,
    /// The modules' hello period, microseconds: after a relay reset the relay relearns its
    /// neighbours from their hellos, so cable checks wait three periods before they trust
    /// what it says.
    pub hello_period_us: u64,
    /// Number of the first sweep; `None`: taken from the system clock, so that a program
    /// restarted within a second does not reuse the numbers its last run's sweeps had, which
    /// the modules still remember and would decline.
    pub first_sweep: Option<u16>,
}

/// Soonest a health check follows the last one when a frame looks wrong, microseconds.
pub const CHECK_SOON_US: u64 = 100_000;

/// Enumerations [`Bridge::connect`] repeats, a hello period apart, while the map has a link
/// listed from one end only (neighbour tables read before every hello was heard).
pub const SETTLE_ENUMERATIONS: usize = 3;

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            requester: RequesterConfig::default(),
            connect_attempts: 3,
            budget_us: None,
            margin_us: 2_000,
            baud: 1_000_000,
            check_interval_us: Some(1_000_000),
            hello_period_us: meshtwin_firmware::config::Settings::DEFAULT.hello_period_ms as u64
                * 1000,
            first_sweep: None,
        }
    }
}

/// Counters of everything that went wrong (or right) on the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stats {
    /// Frames produced.
    pub frames: u64,
    /// Sweeps whose last batch carried `INCOMPLETE` (a module gave up on a child).
    pub incomplete_sweeps: u64,
    /// Sweeps that did not end within their budget plus slack.
    pub timed_out_sweeps: u64,
    /// Frame entries left `null` because the module's record did not arrive.
    pub missing_readings: u64,
    /// Records from modules not in the frame order.
    pub unexpected_records: u64,
    /// Frames from the relay that failed CRC, COBS or layout checks.
    pub rejected_frames: u64,
    /// Command timeouts: each time a command's timeout passed with no reply (the requester
    /// then resends it or, after its retries, fails it).
    pub command_timeouts: u64,
    /// Commands that got no reply after all retries.
    pub failed_commands: u64,
    /// Valid frames that answered nothing in flight (late duplicates, old sweeps).
    pub stray_frames: u64,
    /// Health checks run (relay identity plus a neighbours sweep).
    pub health_checks: u64,
    /// Relay restarts detected (its uptime went back, or another relay answered).
    pub relay_resets: u64,
    /// Cabling changes detected and taken into the map (a cable swapped, a module unplugged
    /// or plugged in): each one a new map from two agreeing neighbours sweeps.
    pub topology_changes: u64,
    /// Times the port vanished (a relay reset re-enumerating on USB), for a link that can
    /// open it again ([`crate::ReopeningLink`]).
    pub port_losses: u64,
    /// Times the port was opened again.
    pub port_reopens: u64,
    /// Frames held back to the pace of the last nearly complete sweep (more than half of
    /// their modules missing, after a relay reset or with the mesh cut off).
    pub paced_frames: u64,
    /// Records of a sweep from a module ID already heard in that sweep, dropped (the first
    /// is kept): two modules that share one ID (the neighbour tables then disagree too,
    /// [`MapProblem::OneSided`]), or a module that answered twice.
    pub duplicate_records: u64,
}

impl std::fmt::Display for Stats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "frames {}, missing {}, incomplete sweeps {}, timed-out sweeps {}, CRC/format errors {}, \
             timeouts {}, failed commands {}, stray {}, relay resets {}, topology changes {}, checks {}, \
             port losses {}, reopens {}, paced {}, duplicate records {}",
            self.frames,
            self.missing_readings,
            self.incomplete_sweeps,
            self.timed_out_sweeps,
            self.rejected_frames,
            self.command_timeouts,
            self.failed_commands,
            self.stray_frames,
            self.relay_resets,
            self.topology_changes,
            self.health_checks,
            self.port_losses,
            self.port_reopens,
            self.paced_frames,
            self.duplicate_records
        )
    }
}

/// A first sweep number from the system clock: its milliseconds (modulo 2^16). A run numbers
/// fewer sweeps than it lasts milliseconds (a sweep takes several), so a program restarted
/// at once starts past the last number its previous run reached, which the modules may
/// still remember.
fn sweep_from_clock() -> u16 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    (now.as_millis() % 65_536) as u16
}

/// Adds each record's body (as `body` gives it, skipped where `None`) under its module ID
/// unless that ID is already there; returns how many were already there.
fn keep_first<T>(
    into: &mut BTreeMap<u64, T>,
    records: &[Record],
    body: impl Fn(&RecordData) -> Option<T>,
) -> u64 {
    let mut duplicates = 0;
    for r in records {
        let Some(v) = body(&r.data) else { continue };
        match into.entry(r.id) {
            std::collections::btree_map::Entry::Occupied(_) => duplicates += 1,
            std::collections::btree_map::Entry::Vacant(e) => {
                e.insert(v);
            }
        }
    }
    duplicates
}

/// A cable as the neighbour tables give it: (module, port) to (module, port), listed from
/// each end.
pub type Cable = ((u64, u8), (u64, u8));

/// Something the health checks found, for the caller to report and act on
/// ([`Bridge::take_notices`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Notice {
    /// The relay restarted: it forgot its neighbours, sweep and counters.
    RelayReset {
        /// The relay's ID now.
        relay: u64,
        /// Its uptime now, milliseconds.
        uptime_ms: u32,
        /// Its uptime at the check before, milliseconds.
        was_ms: u32,
    },
    /// The cabling changed and the map was rebuilt from the neighbour tables.
    TopologyChanged {
        /// Cables (from each end) that are new.
        added: Vec<Cable>,
        /// Cables (from each end) that are gone.
        removed: Vec<Cable>,
        /// Modules in the new map.
        modules: usize,
    },
    /// The link's port vanished or came back ([`crate::ReopeningLink`]); a check of the
    /// relay follows a reopen at once.
    Port(LinkEvent),
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Notice::RelayReset {
                relay,
                uptime_ms,
                was_ms,
            } => write!(
                f,
                "relay {relay:#018x} restarted (uptime {uptime_ms} ms, {was_ms} ms at the last check)"
            ),
            Notice::TopologyChanged {
                added,
                removed,
                modules,
            } => {
                write!(
                    f,
                    "cabling changed: {} cable end(s) new, {} gone; {modules} modules mapped",
                    added.len(),
                    removed.len()
                )?;
                for ((a, p), (b, q)) in added.iter().take(8) {
                    write!(f, "; now {a:#018x} port {p} -> {b:#018x} port {q}")?;
                }
                Ok(())
            }
            Notice::Port(e) => write!(f, "{e}"),
        }
    }
}

/// What a control sweep ([`Bridge::control_sweep`]) brought back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ControlSweep {
    /// Each answering module's band controllers.
    pub status: BTreeMap<u64, ControlStatus>,
    /// The sweep ended complete: every reachable module answered.
    pub complete: bool,
}

impl ControlSweep {
    /// Every band stopped by a fault: (module ID, band, fault), by module ID then band.
    pub fn faults(&self) -> Vec<(u64, usize, meshtwin_firmware::control::ControlFault)> {
        self.status
            .iter()
            .flat_map(|(&id, c)| c.faults().map(move |(b, f)| (id, b, f)))
            .collect()
    }
}

/// One sweep's frame and how complete it is.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepFrame {
    /// The frame: `t` = seconds from connect to the sweep request, `seq` counts frames.
    pub frame: Frame,
    /// Sweep number all its readings came from.
    pub sweep: u16,
    /// Entries left `null` (no record, or a record with no usable reading).
    pub missing: usize,
    /// The last batch said a module gave up on a child.
    pub incomplete: bool,
    /// The sweep never sent its last batch.
    pub timed_out: bool,
}

/// The computer's side of the mesh over one link.
pub struct Bridge<L: Link> {
    link: L,
    requester: Requester,
    config: BridgeConfig,
    start: Instant,
    map: MeshMap,
    unreached: Vec<Hops>,
    events: VecDeque<Event>,
    stats: Stats,
    seq: u64,
    relay_uptime: Option<(u64, u32, u64)>,
    next_check_us: u64,
    last_check_us: u64,
    quiet_until_us: u64,
    candidate: Option<Vec<Cable>>,
    last_missing: usize,
    notices: Vec<Notice>,
    pace_us: Option<u64>,
}

impl<L: Link> Bridge<L> {
    /// Opens the conversation: asks the relay to identify itself, then enumerates the mesh
    /// breadth-first (one list-neighbours command per module, as in the paper).
    pub fn connect(link: L, config: BridgeConfig) -> Result<Self, BridgeError> {
        let mut b = Bridge {
            link,
            requester: Requester::with_first_sweep(
                config.requester,
                config.first_sweep.unwrap_or_else(sweep_from_clock),
            ),
            config,
            start: Instant::now(),
            map: MeshMap::default(),
            unreached: Vec::new(),
            events: VecDeque::new(),
            stats: Stats::default(),
            seq: 0,
            relay_uptime: None,
            next_check_us: 0,
            last_check_us: 0,
            quiet_until_us: 0,
            candidate: None,
            last_missing: 0,
            notices: Vec::new(),
            pace_us: None,
        };
        let mut relay = None;
        for _ in 0..config.connect_attempts.max(1) {
            if let Some(Message::Reply(Record { id, data })) = b.request(&[], Message::Identify)? {
                if let RecordData::Identity(i) = data {
                    b.relay_uptime = Some((id, i.uptime_ms, b.now_us()));
                }
                relay = Some(id);
                break;
            }
        }
        let relay = relay.ok_or(BridgeError::NoRelay(config.connect_attempts.max(1)))?;
        tracing::info!("relay {relay:#018x} answered");
        b.enumerate()?;
        // Tables read just after power-up may not have heard every neighbour yet (a module
        // that started later, a hello lost on a cable): a link listed from one end only is
        // read again after a hello period, a few times, before the map is taken as it is.
        for _ in 0..SETTLE_ENUMERATIONS {
            let one_sided = b.one_sided_links();
            if one_sided == 0 {
                break;
            }
            tracing::info!(
                "{one_sided} link(s) listed from one end only: enumerating again after a hello period"
            );
            b.idle_until(b.now_us().saturating_add(b.config.hello_period_us))?;
            b.enumerate()?;
        }
        b.last_check_us = b.now_us();
        b.next_check_us = b
            .last_check_us
            .saturating_add(config.check_interval_us.unwrap_or(u64::MAX / 4));
        Ok(b)
    }

    /// What the health checks found since the last call.
    pub fn take_notices(&mut self) -> Vec<Notice> {
        std::mem::take(&mut self.notices)
    }

    /// Runs a health check now (as [`Bridge::next_frame`] does on its schedule): the relay's
    /// identity, then, unless the relay restarted within three hello periods, one neighbours
    /// sweep. A table that differs from the map is taken into it when the next check finds
    /// the same cables, listed alike from both ends (a swap in progress is not). Findings are
    /// counted in [`Stats`], logged as warnings and kept for [`Bridge::take_notices`].
    pub fn check(&mut self) -> Result<(), BridgeError> {
        self.stats.health_checks += 1;
        let now = self.now_us();
        self.last_check_us = now;
        let interval = self.config.check_interval_us.unwrap_or(u64::MAX / 4);
        self.next_check_us = now.saturating_add(interval);
        if let Some(Message::Reply(Record {
            id,
            data: RecordData::Identity(i),
        })) = self.request(&[], Message::Identify)?
        {
            let at = self.now_us();
            if let Some((was_id, was_ms, was_at)) = self.relay_uptime {
                let elapsed_ms = (at.saturating_sub(was_at) / 1000) as i64;
                let advanced = i.uptime_ms.wrapping_sub(was_ms) as i32 as i64;
                if was_id != id || advanced < elapsed_ms / 2 {
                    self.stats.relay_resets += 1;
                    let n = Notice::RelayReset {
                        relay: id,
                        uptime_ms: i.uptime_ms,
                        was_ms,
                    };
                    tracing::warn!("{n}");
                    self.notices.push(n);
                    self.map.relay = id;
                    self.candidate = None;
                    self.quiet_until_us =
                        at.saturating_add(self.config.hello_period_us.saturating_mul(3));
                }
            }
            self.relay_uptime = Some((id, i.uptime_ms, at));
        }
        let now = self.now_us();
        if now < self.quiet_until_us {
            self.next_check_us = self.next_check_us.min(self.quiet_until_us);
            return Ok(());
        }
        let Some(tables) = self.neighbour_sweep()? else {
            self.next_check_us = self.next_check_us.min(now + CHECK_SOON_US);
            return Ok(());
        };
        let mut seen: Vec<Cable> = Vec::new();
        for (id, t) in &tables {
            for (p, n) in t.ports.iter().enumerate() {
                if let Some(n) = n {
                    seen.push(((*id, p as u8), (n.id, n.port)));
                }
            }
        }
        seen.sort();
        let mut known = self.map.links();
        known.sort();
        let same_modules = tables.len() == self.map.modules.len()
            && tables.keys().all(|id| self.map.modules.contains_key(id));
        if seen == known && same_modules {
            self.candidate = None;
            return Ok(());
        }
        // Every cable listed alike from both ends (a module whose table did not come can
        // not say; a swap in progress shows one end updated and the other not).
        let set: std::collections::HashSet<&Cable> = seen.iter().collect();
        let symmetric = seen
            .iter()
            .all(|(a, b)| !tables.contains_key(&b.0) || set.contains(&(*b, *a)));
        if !symmetric || self.candidate.as_ref() != Some(&seen) {
            self.candidate = symmetric.then_some(seen);
            self.next_check_us = self
                .next_check_us
                .min(now.saturating_add(self.config.hello_period_us.min(interval)));
            return Ok(());
        }
        self.candidate = None;
        let relay = self.map.relay;
        let known_set: std::collections::HashSet<&Cable> = known.iter().collect();
        let added: Vec<Cable> = seen
            .iter()
            .filter(|c| !known_set.contains(c))
            .copied()
            .collect();
        let removed: Vec<Cable> = known.iter().filter(|c| !set.contains(c)).copied().collect();
        self.map = MeshMap::build(relay, &tables);
        self.unreached.clear();
        self.stats.topology_changes += 1;
        let n = Notice::TopologyChanged {
            added,
            removed,
            modules: self.map.modules.len(),
        };
        tracing::warn!("{n}");
        self.notices.push(n);
        Ok(())
    }

    /// One neighbours sweep: every module's table, or `None` when the sweep timed out or came
    /// back incomplete (then it proves nothing).
    fn neighbour_sweep(&mut self) -> Result<Option<BTreeMap<u64, NeighbourTable>>, BridgeError> {
        let (tables, complete) = self.sweep_records(Query::Neighbours, |d| match d {
            RecordData::Neighbours(t) => Some(*t),
            _ => None,
        })?;
        Ok(complete.then_some(tables))
    }

    /// One control sweep: what every module's band controllers are doing, so a computer
    /// driving an actuated mesh learns which motors stopped on their own and why
    /// ([`ControlStatus::faults`]). Modules of firmware 0.1 do not answer it.
    pub fn control_sweep(&mut self) -> Result<ControlSweep, BridgeError> {
        let (status, complete) = self.sweep_records(Query::Control, |d| match d {
            RecordData::Control(c) => Some(*c),
            _ => None,
        })?;
        Ok(ControlSweep { status, complete })
    }

    /// One sweep of `query`: the first record of each module (its body as `body` takes it),
    /// and whether the sweep ended complete (not timed out, not marked incomplete).
    fn sweep_records<T>(
        &mut self,
        query: Query,
        body: impl Fn(&RecordData) -> Option<T>,
    ) -> Result<(BTreeMap<u64, T>, bool), BridgeError> {
        self.events.clear();
        let budget = self.budget_for(query);
        let sweep = self
            .requester
            .sweep(query, budget, self.config.margin_us, self.now_us())?;
        let mut records = BTreeMap::new();
        loop {
            self.pump(Duration::from_millis(50))?;
            while let Some(ev) = self.events.pop_front() {
                match ev {
                    Event::SweepBatch(b) if b.sweep == sweep => {
                        let duplicates = keep_first(&mut records, &b.records, &body);
                        self.count_duplicates(duplicates, sweep);
                        if b.flags & sweep_flags::LAST != 0 {
                            let complete = b.flags & sweep_flags::INCOMPLETE == 0;
                            return Ok((records, complete));
                        }
                    }
                    Event::SweepTimedOut { sweep: s } if s == sweep => return Ok((records, false)),
                    _ => {}
                }
            }
        }
    }

    /// Counts records dropped as duplicates in `sweep`, with a warning.
    fn count_duplicates(&mut self, duplicates: u64, sweep: u16) {
        if duplicates > 0 {
            tracing::warn!(
                "sweep {sweep}: {duplicates} record(s) from a module ID already heard in it \
                 dropped (two modules with one ID?)"
            );
            self.stats.duplicate_records += duplicates;
        }
    }

    /// Enumerates again (after a cable change); returns the number of modules reached.
    pub fn enumerate(&mut self) -> Result<usize, BridgeError> {
        let mut e = Enumerator::new();
        while let Some(route) = e.next_route() {
            match self.request(&route, Message::ListNeighbours)? {
                Some(Message::Reply(Record {
                    id,
                    data: RecordData::Neighbours(t),
                })) => e.on_table(&route, id, t),
                _ => e.on_failed(route),
            }
        }
        self.map = e.map();
        self.unreached = e.failed().to_vec();
        tracing::info!(
            "enumerated {} modules ({} routes unanswered)",
            self.map.modules.len(),
            self.unreached.len()
        );
        Ok(self.map.modules.len())
    }

    /// Keeps the link moving until `until_us` on the bridge's clock, dropping what arrives
    /// (nothing is in flight).
    fn idle_until(&mut self, until_us: u64) -> Result<(), BridgeError> {
        while self.now_us() < until_us {
            let left = until_us.saturating_sub(self.now_us());
            self.pump(Duration::from_micros(left))?;
            self.events.clear();
        }
        Ok(())
    }

    /// Links of the map listed from one end only (`MeshMap::problems`).
    fn one_sided_links(&self) -> usize {
        let tables: BTreeMap<u64, NeighbourTable> = self
            .map
            .modules
            .iter()
            .map(|(&id, m)| (id, m.neighbours))
            .collect();
        self.map
            .problems(&tables)
            .iter()
            .filter(|p| matches!(p, MapProblem::OneSided { .. }))
            .count()
    }

    /// The mesh as enumerated: module IDs, breadth-first routes and neighbour tables.
    pub fn map(&self) -> &MeshMap {
        &self.map
    }

    /// Routes that did not answer during the last enumeration.
    pub fn unreached(&self) -> &[Hops] {
        &self.unreached
    }

    /// The counters so far.
    pub fn stats(&self) -> Stats {
        self.stats
    }

    /// Module IDs in breadth-first order from the relay (a default frame order).
    pub fn module_ids(&self) -> Vec<u64> {
        let mut v: Vec<(usize, &Hops, u64)> = self
            .map
            .modules
            .iter()
            .map(|(id, m)| (m.depth, &m.route, *id))
            .collect();
        v.sort();
        v.into_iter().map(|(_, _, id)| id).collect()
    }

    /// The sweep budget in use, microseconds.
    pub fn budget_us(&self) -> u32 {
        self.budget_for(Query::Lengths)
    }

    fn budget_for(&self, query: Query) -> u32 {
        let scale = query.record_len() as f64 / Query::Lengths.record_len() as f64;
        let given = self
            .config
            .budget_us
            .map(|b| (b as f64 * scale.max(1.0)) as u32);
        given.unwrap_or_else(|| {
            let n = self.map.modules.len().max(1) as f64;
            let byte_us = 10e6 / self.config.baud.max(1) as f64;
            (8.0 * n * query.record_len() as f64 * byte_us).max(200_000.0) as u32
        })
    }

    fn now_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }

    /// Writes what the requester queued, waits up to `wait` for bytes, feeds them and the
    /// clock to the requester, and queues its events (counting them in the stats).
    fn pump(&mut self, wait: Duration) -> Result<(), BridgeError> {
        let mut out = [0u8; 4096];
        loop {
            let n = self.requester.pop_tx(&mut out);
            if n == 0 {
                break;
            }
            self.link.write_all_bytes(&out[..n])?;
        }
        let now = self.now_us();
        let wait = match self.requester.next_deadline_us() {
            Some(d) => wait.min(Duration::from_micros(d.saturating_sub(now))),
            None => wait,
        };
        let mut buf = [0u8; 4096];
        let n = self.link.read_timeout(&mut buf, wait)?;
        let now = self.now_us();
        for e in self.link.take_events() {
            match e {
                LinkEvent::Lost { .. } => self.stats.port_losses += 1,
                LinkEvent::Reopened { .. } => {
                    self.stats.port_reopens += 1;
                    // Whatever came back may be a relay that restarted: check it now.
                    if self.config.check_interval_us.is_some() {
                        self.next_check_us = now;
                    }
                }
            }
            self.notices.push(Notice::Port(e));
        }
        for &byte in &buf[..n] {
            if let Some(ev) = self.requester.receive_byte(byte, now) {
                self.note(ev);
            }
        }
        while let Some(ev) = self.requester.poll(now) {
            self.note(ev);
        }
        Ok(())
    }

    fn note(&mut self, ev: Event) {
        match &ev {
            Event::Rejected(e) => {
                tracing::debug!("rejected frame from the relay: {e}");
                self.stats.rejected_frames += 1;
            }
            Event::Failed { route, .. } => {
                tracing::debug!("command to route {route:?} failed");
                self.stats.failed_commands += 1;
            }
            Event::SweepTimedOut { .. } => self.stats.timed_out_sweeps += 1,
            Event::Stray(_) => self.stats.stray_frames += 1,
            _ => {}
        }
        self.events.push_back(ev);
    }

    /// Sends target band extensions to the actuated module `id` (along its route in the map)
    /// and waits for its answer: `Ok(Ok(()))` when it acknowledged the targets (its own ID,
    /// the set-targets command), `Ok(Err(why))` when it refused (not actuated, a bad target),
    /// another module answered on its route, it timed out or is not in the map.
    pub fn set_targets(
        &mut self,
        id: u64,
        targets: Targets,
    ) -> Result<Result<(), String>, BridgeError> {
        let Some(route) = self.map.modules.get(&id).map(|m| m.route.clone()) else {
            return Ok(Err(format!("module {id:#018x} is not in the map")));
        };
        Ok(match self.request(&route, Message::SetTargets(targets))? {
            Some(Message::Ack { id: from, command })
                if from == id && command == mtype::SET_TARGETS =>
            {
                Ok(())
            }
            Some(Message::Nack { id: from, code, .. }) if from == id => {
                Err(format!("module {id:#018x} refused: {code:?}"))
            }
            // The module on the map's route is another one (a cable moved since the map).
            Some(Message::Nack { id: from, code, .. }) => Err(format!(
                "module {from:#018x} answered for {id:#018x}, on its route, and refused: {code:?}"
            )),
            Some(other) => Err(format!("module {id:#018x} answered {other:?}")),
            None => Err(format!("module {id:#018x} did not answer")),
        })
    }

    /// Sends one command and waits for its reply (`None` after all retries).
    fn request(&mut self, route: &[u8], message: Message) -> Result<Option<Message>, BridgeError> {
        let tag = self.requester.send(route, message, self.now_us())?;
        let mut sent_at = self.now_us();
        loop {
            self.pump(Duration::from_millis(50))?;
            while let Some(ev) = self.events.pop_front() {
                match ev {
                    Event::Reply {
                        tag: t, message, ..
                    } if t == tag => return Ok(Some(message)),
                    Event::Failed { tag: t, .. } if t == tag => return Ok(None),
                    _ => {}
                }
            }
            // A resend happened when the deadline passed without a reply.
            let now = self.now_us();
            if now >= sent_at + self.config.requester.timeout_us {
                self.stats.command_timeouts += 1;
                sent_at = now;
            }
        }
    }

    /// Runs one sweep of lengths and returns its frame: entry `k` is the reading of module
    /// `order[k]` (`null` where its record did not come, or where `order[k]` is `None`: an
    /// edge no module was found for), read for a scene sensing `sensors`. `order` holds
    /// module IDs (`u64`, as [`Bridge::module_ids`] lists them) or `Option<u64>` (as
    /// [`crate::Assignment::ids`]); every ID is a module's, 0 among them.
    /// Every reading in a frame comes from the same sweep; records of older sweeps arriving
    /// late are counted as stray and dropped.
    ///
    /// A health check ([`Bridge::check`]) runs first when one is due.
    pub fn next_frame<Id: Copy + Into<Option<u64>>>(
        &mut self,
        order: &[Id],
        sensors: Sensors,
    ) -> Result<SweepFrame, BridgeError> {
        self.next_frame_oriented(order, &[], sensors)
    }

    /// As [`Bridge::next_frame`], with `reversed[k]` true where module `order[k]` is installed
    /// the other way round along its edge ([`crate::Assignment::reversed`]): its side a is the
    /// edge's side b, so its sides are exchanged in the reading. Missing entries are false.
    pub fn next_frame_oriented<Id: Copy + Into<Option<u64>>>(
        &mut self,
        order: &[Id],
        reversed: &[bool],
        sensors: Sensors,
    ) -> Result<SweepFrame, BridgeError> {
        if self.config.check_interval_us.is_some() && self.now_us() >= self.next_check_us {
            self.check()?;
        }
        self.events.clear();
        let t = self.start.elapsed().as_secs_f64();
        let started_us = self.now_us();
        let sweep = self.requester.sweep(
            Query::Lengths,
            self.budget_us(),
            self.config.margin_us,
            self.now_us(),
        )?;
        let mut got: BTreeMap<u64, Lengths> = BTreeMap::new();
        let (mut incomplete, mut timed_out) = (false, false);
        'sweep: loop {
            self.pump(Duration::from_millis(50))?;
            while let Some(ev) = self.events.pop_front() {
                match ev {
                    Event::SweepBatch(b) if b.sweep == sweep => {
                        let duplicates = keep_first(&mut got, &b.records, |d| match d {
                            RecordData::Lengths(l) => Some(*l),
                            _ => None,
                        });
                        self.count_duplicates(duplicates, sweep);
                        if b.flags & sweep_flags::LAST != 0 {
                            incomplete = b.flags & sweep_flags::INCOMPLETE != 0;
                            break 'sweep;
                        }
                    }
                    Event::SweepTimedOut { sweep: s } if s == sweep => {
                        timed_out = true;
                        break 'sweep;
                    }
                    _ => {}
                }
            }
        }
        let order: Vec<Option<u64>> = order.iter().map(|&id| id.into()).collect();
        let edges: Vec<_> = order
            .iter()
            .enumerate()
            .map(|(k, id)| {
                let r = id
                    .and_then(|id| got.get(&id))
                    .and_then(|l| reading_from_lengths(l, sensors));
                match reversed.get(k) {
                    Some(true) => r.map(reversed_reading),
                    _ => r,
                }
            })
            .collect();
        let missing = edges.iter().filter(|e| e.is_none()).count();
        // A relay that forgot its mesh (just reset) or a mesh cut off answers sweeps almost
        // at once: hold such frames to the pace of the last sweep that came nearly whole
        // rather than flood the caller with empty frames.
        let took_us = self.now_us().saturating_sub(started_us);
        if missing * 4 <= order.len() && !timed_out {
            self.pace_us = Some(took_us);
        } else if missing * 2 > order.len()
            && let Some(pace) = self.pace_us
            && took_us < pace
        {
            self.stats.paced_frames += 1;
            self.idle_until(started_us + pace)?;
        }
        let jump = missing >= self.last_missing + (order.len() / 4).max(2);
        if self.config.check_interval_us.is_some() && (timed_out || jump) {
            self.next_check_us = self.next_check_us.min(self.last_check_us + CHECK_SOON_US);
        }
        self.last_missing = missing;
        let wanted: std::collections::HashSet<u64> = order.iter().flatten().copied().collect();
        let unexpected = got.keys().filter(|id| !wanted.contains(id)).count();
        self.stats.frames += 1;
        self.stats.missing_readings += missing as u64;
        self.stats.unexpected_records += unexpected as u64;
        self.stats.incomplete_sweeps += incomplete as u64;
        let mut frame = Frame::new(t, edges);
        frame.seq = Some(self.seq);
        self.seq += 1;
        Ok(SweepFrame {
            frame,
            sweep,
            missing,
            incomplete,
            timed_out,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshtwin_firmware::frame::{FrameDecoder, encode_frame};
    use meshtwin_firmware::packet::{BandStatus, Identity, ModuleKind, NackCode, Packet, Routed};

    const RELAY: u64 = 0x51;

    /// A relay alone on USB that answers identify and list neighbours, and answers a set
    /// targets command with `answer`.
    struct ScriptedRelay {
        decoder: FrameDecoder,
        out: VecDeque<u8>,
        answer: Message,
    }

    impl Link for ScriptedRelay {
        fn read_timeout(&mut self, buf: &mut [u8], _: Duration) -> std::io::Result<usize> {
            let n = buf.len().min(self.out.len());
            for b in &mut buf[..n] {
                *b = self.out.pop_front().unwrap_or(0);
            }
            Ok(n)
        }

        fn write_all_bytes(&mut self, bytes: &[u8]) -> std::io::Result<()> {
            for &b in bytes {
                let Some(Ok(Packet::Routed(r))) = self.decoder.push(b) else {
                    continue;
                };
                let message = match r.message {
                    Message::Identify => Message::Reply(Record {
                        id: RELAY,
                        data: RecordData::Identity(Identity {
                            kind: ModuleKind::Actuated,
                            firmware: [0, 2],
                            bands: 0x0F,
                            uptime_ms: 1,
                        }),
                    }),
                    Message::ListNeighbours => Message::Reply(Record {
                        id: RELAY,
                        data: RecordData::Neighbours(NeighbourTable::default()),
                    }),
                    Message::SetTargets(_) => self.answer,
                    _ => continue,
                };
                let reply = Packet::Routed(Routed {
                    tag: r.tag,
                    hop: 0,
                    route: Hops::new(),
                    ret: Hops::new(),
                    message,
                });
                self.out.extend(encode_frame(&reply).iter());
            }
            Ok(())
        }
    }

    fn set_targets_answered(answer: Message) -> Result<(), String> {
        let link = ScriptedRelay {
            decoder: FrameDecoder::new(),
            out: VecDeque::new(),
            answer,
        };
        let config = BridgeConfig {
            check_interval_us: None,
            first_sweep: Some(1),
            ..BridgeConfig::default()
        };
        let mut bridge = Bridge::connect(link, config).unwrap();
        let targets = Targets {
            mask: 0x0F,
            extension: [1_000; 4],
            timeout_ms: 1_000,
        };
        bridge.set_targets(RELAY, targets).unwrap()
    }

    #[test]
    fn set_targets_takes_only_the_module_s_own_answer_to_set_targets() {
        let ack = |id, command| Message::Ack { id, command };
        assert_eq!(set_targets_answered(ack(RELAY, mtype::SET_TARGETS)), Ok(()));
        // An acknowledgement of another command is no acknowledgement of the targets.
        let err = set_targets_answered(ack(RELAY, mtype::STOP)).unwrap_err();
        assert!(err.contains("answered"), "{err}");
        // A refusal from another module than the one asked (a cable moved since the map)
        // names that module, not the one asked.
        let nack = |id| Message::Nack {
            id,
            command: mtype::SET_TARGETS,
            code: NackCode::NotActuated,
        };
        let err = set_targets_answered(nack(RELAY)).unwrap_err();
        assert!(
            err.contains("refused") && err.contains("0x0000000000000051"),
            "{err}"
        );
        let err = set_targets_answered(nack(0x77)).unwrap_err();
        assert!(
            err.contains("0x0000000000000077") && err.contains("answered for"),
            "{err}"
        );
    }

    fn lengths(length: u16) -> RecordData {
        RecordData::Lengths(Lengths {
            status: [BandStatus::Ok; 4],
            extension: [0; 4],
            length,
            bend: [0, 0],
        })
    }

    #[test]
    fn a_second_record_of_one_module_id_is_counted_and_the_first_kept() {
        let identity = RecordData::Identity(Identity {
            kind: ModuleKind::Sensing,
            firmware: [0, 2],
            bands: 0x0F,
            uptime_ms: 0,
        });
        let records = [
            Record {
                id: 7,
                data: lengths(30_000),
            },
            Record {
                id: 8,
                data: lengths(31_000),
            },
            // Two modules sharing ID 7.
            Record {
                id: 7,
                data: lengths(45_000),
            },
            // Not a lengths record: skipped, not a duplicate.
            Record {
                id: 8,
                data: identity,
            },
        ];
        let mut got = BTreeMap::new();
        let length = |d: &RecordData| match d {
            RecordData::Lengths(l) => Some(l.length),
            _ => None,
        };
        let dup = keep_first(&mut got, &records, length);
        assert_eq!(dup, 1);
        assert_eq!(got, BTreeMap::from([(7, 30_000), (8, 31_000)]));
        // A later batch of the same sweep: ID 8 again.
        let dup = keep_first(&mut got, &records[1..2], length);
        assert_eq!(dup, 1);
        assert_eq!(got[&8], 31_000);
    }
}
