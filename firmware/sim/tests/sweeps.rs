//! Sweeps against the state a mesh keeps between them: overlapping sweeps, a restarted
//! computer program numbering its sweeps from the start again.

use meshtwin_firmware::host::{Requester, RequesterConfig};
use meshtwin_firmware::packet::*;
use meshtwin_meshsim::{MeshSim, SimConfig, SimHost, Topology};

fn host(t: Topology) -> SimHost {
    let mut h = SimHost::new(
        MeshSim::new(t, SimConfig::default()).unwrap(),
        RequesterConfig::default(),
    );
    h.sim.advance(5_000);
    h
}

/// Frames decoded by every module so far.
fn frames_in(h: &SimHost) -> u64 {
    (0..h.sim.topology().modules.len())
        .map(|i| h.sim.module(i).stats().frames_in as u64)
        .sum()
}

/// Frames the mesh handles in `us` of simulated time.
fn traffic(h: &mut SimHost, us: u64) -> u64 {
    let before = frames_in(h);
    h.sim.advance(us);
    frames_in(h) - before
}

#[test]
fn overlapping_sweeps_do_not_storm_and_the_newest_completes() {
    let mut h = host(Topology::wall());
    let n = h.sim.topology().modules.len();
    let idle = traffic(&mut h, 1_000_000);
    let before = frames_in(&h);
    let s = h.sweep(Query::Identity, 100_000, 2_000, 200_000);
    assert_eq!(
        (s.records.len(), s.last_flags),
        (n, Some(sweep_flags::LAST))
    );
    let one = frames_in(&h) - before;
    h.sim.advance(1_000_000);

    // More sweeps abandoned at once by the computer than a module remembers, then one more.
    let before = frames_in(&h);
    let t = h.sim.now_us();
    let abandoned = meshtwin_firmware::module::RECENT_SWEEPS as u64 + 1;
    for _ in 0..abandoned {
        h.requester
            .sweep(Query::Identity, 100_000, 2_000, t)
            .unwrap();
    }
    let s = h.sweep(Query::Identity, 100_000, 2_000, 200_000);
    assert_eq!(s.last_flags, Some(sweep_flags::LAST), "newest sweep");
    let mut ids: Vec<u64> = s.records.iter().map(|r| r.id).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), n);
    let all = frames_in(&h) - before;
    let sweeps = abandoned + 1;
    assert!(
        all <= sweeps * one,
        "{all} frames for {sweeps} sweeps, {one} for one"
    );
    // And the mesh is quiet again: hellos only.
    let after = traffic(&mut h, 1_000_000);
    assert!(
        after <= idle + idle / 10,
        "{after} frames a second after, {idle} idle"
    );
}

#[test]
fn a_restarted_computer_reusing_a_sweep_number_reads_every_module() {
    let mut h = host(Topology::wall());
    let n = h.sim.topology().modules.len();
    let s = h.sweep(Query::Lengths, 100_000, 2_000, 200_000);
    assert_eq!(
        (s.records.len(), s.last_flags),
        (n, Some(sweep_flags::LAST))
    );
    // The program is run again: a new requester, numbering from the start.
    h.sim.advance(2_000_000);
    h.requester = Requester::new(RequesterConfig::default());
    let s = h.sweep(Query::Lengths, 100_000, 2_000, 200_000);
    assert_eq!(s.last_flags, Some(sweep_flags::LAST));
    assert_eq!(
        s.records.len(),
        n,
        "the relay declined a number it had seen"
    );
    // The relay restarted as well (a power cycle of the relay only).
    h.sim.advance(2_000_000);
    h.requester = Requester::new(RequesterConfig::default());
    let relay = h.sim.topology().relay;
    h.sim.restart_module(relay);
    // One hello period: the relay has heard from every neighbour again.
    h.sim.advance(600_000);
    let s = h.sweep(Query::Lengths, 100_000, 2_000, 200_000);
    assert_eq!(s.last_flags, Some(sweep_flags::LAST));
    assert_eq!(
        s.records.len(),
        n,
        "its neighbours declined a number they had seen"
    );
}
