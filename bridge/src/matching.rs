//! Matching the enumerated mesh to a scene: which module is which scene edge, by a given ID
//! map ([`check_id_map`], [`check_cabling_with_ids`]) or, when the IDs are new, by the
//! structure of the cabling alone ([`match_topology`]), with every disagreement between the
//! map, the mesh and the scene reported.
//!
//! # The cabling convention
//!
//! A scene is a winged-edge quad net: each edge is a T-Module, and its four wing edges
//! (left previous, left next, right previous, right next: [`meshtwin::topology::LEFT_PREV`]
//! and the rest) are the modules it is cabled to. A module installed along its edge (its end
//! a at the edge's first vertex) has its port `k` cabled to wing `k`, reaching the wing's
//! port that faces back; installed the other way round (end a at the second vertex, which
//! also swaps its left and right), port `k` reaches wing `k ^ 2`. This is how
//! [`crate::mesh_of_scene`] cables the simulated mesh. Since the ports go round the module
//! (first vertex left, second vertex left, second vertex right, first vertex right), the
//! convention has a handedness: a mirror image of the net is not a match, a rotation is.

use std::collections::{BinaryHeap, HashMap, HashSet};

use meshtwin::Scene;
use meshtwin::topology::Edge;
use meshtwin_firmware::host::MeshMap;
use meshtwin_firmware::packet::UART_PORTS;

/// One disagreement between the ID map, the enumerated mesh and the scene.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Mismatch {
    /// The map has a different number of entries than the scene has edges.
    EdgeCount {
        /// Entries in the map.
        map: usize,
        /// Edges in the scene.
        scene: usize,
    },
    /// A module ID is given for two scene edges.
    DuplicateId {
        /// The ID.
        id: u64,
        /// The two edges.
        edges: [usize; 2],
    },
    /// The module mapped to a scene edge was not found in the mesh.
    NotInMesh {
        /// Scene edge.
        edge: usize,
        /// Module ID.
        id: u64,
    },
    /// A module in the mesh is in no scene edge (an extra module).
    NotInScene {
        /// Module ID.
        id: u64,
    },
    /// Two modules are cabled but their scene edges share no vertex.
    CableNotInScene {
        /// Module and port at one end.
        a: (u64, u8),
        /// Module and port at the other end.
        b: (u64, u8),
        /// Their scene edges.
        edges: [usize; 2],
    },
    /// No module of the mesh was found for a scene edge (a missing module).
    NoModule {
        /// Scene edge.
        edge: usize,
    },
    /// A port is cabled otherwise than the scene says.
    WrongCable {
        /// Module and port.
        at: (u64, u8),
        /// The module's scene edge.
        edge: usize,
        /// The far end of the cable on that port: module, port, and the module's scene edge
        /// (`None` for a module matched to no edge).
        far: (u64, u8, Option<usize>),
        /// What the scene puts there: the wing edge, and the module and port matched to it
        /// (`None` for a missing module); `None` when the scene has no wing there.
        expected: Option<(usize, Option<(u64, u8)>)>,
    },
    /// A port is not cabled but the scene puts a matched module there.
    MissingCable {
        /// Module and port.
        at: (u64, u8),
        /// The module's scene edge.
        edge: usize,
        /// The wing edge the scene puts there and its module and port.
        expected: (usize, (u64, u8)),
    },
    /// Other assignments of modules to edges fit the cabling exactly as well as the one
    /// chosen: the mesh alone cannot tell them apart (a symmetry of the scene).
    Ambiguous {
        /// Number of other equally good assignments.
        alternatives: usize,
        /// Scene edges whose module (or its direction) differs in some alternative.
        edges: Vec<usize>,
    },
}

impl std::fmt::Display for Mismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Mismatch::EdgeCount { map, scene } => write!(
                f,
                "the ID map has {map} entries but the scene has {scene} edges"
            ),
            Mismatch::DuplicateId { id, edges } => write!(
                f,
                "module {id:#018x} is given for scene edges {} and {}",
                edges[0], edges[1]
            ),
            Mismatch::NotInMesh { edge, id } => write!(
                f,
                "scene edge {edge}: module {id:#018x} was not found in the mesh"
            ),
            Mismatch::NotInScene { id } => {
                write!(f, "module {id:#018x} is in the mesh but in no scene edge")
            }
            Mismatch::CableNotInScene { a, b, edges } => write!(
                f,
                "module {:#018x} port {} is cabled to module {:#018x} port {}, but their scene edges {} and {} share no vertex",
                a.0, a.1, b.0, b.1, edges[0], edges[1]
            ),
            Mismatch::NoModule { edge } => {
                write!(f, "scene edge {edge}: no module of the mesh fits it")
            }
            Mismatch::WrongCable {
                at,
                edge,
                far,
                expected,
            } => {
                write!(
                    f,
                    "wrong cabling at module {:#018x} (edge {edge}) port {}: it reaches module {:#018x} port {}",
                    at.0, at.1, far.0, far.1
                )?;
                match far.2 {
                    Some(e) => write!(f, " (edge {e})")?,
                    None => write!(f, " (in no edge)")?,
                }
                match expected {
                    Some((w, Some((id, p)))) => {
                        write!(
                            f,
                            "; the scene puts edge {w} there (module {id:#018x} port {p})"
                        )
                    }
                    Some((w, None)) => write!(f, "; the scene puts edge {w} there (no module)"),
                    None => write!(f, "; the scene has no module there"),
                }
            }
            Mismatch::MissingCable { at, edge, expected } => write!(
                f,
                "missing cable at module {:#018x} (edge {edge}) port {}: the scene puts edge {} there (module {:#018x} port {})",
                at.0, at.1, expected.0, expected.1.0, expected.1.1
            ),
            Mismatch::Ambiguous {
                alternatives,
                edges,
            } => write!(
                f,
                "ambiguous: {alternatives} other assignment(s) fit the cabling as well; {} scene edge(s) in doubt (first: {:?}); give the relay's edge or an ID map",
                edges.len(),
                &edges[..edges.len().min(8)]
            ),
        }
    }
}

/// Checks `ids` (entry `k` = the module ID of scene edge `k`) against the enumerated `mesh`
/// and the `scene`; returns every mismatch, in the order above (empty = they agree). Only
/// cables between edges that share no vertex are reported; [`check_cabling_with_ids`] checks
/// every port.
pub fn check_id_map(ids: &[u64], mesh: &MeshMap, scene: &Scene) -> Vec<Mismatch> {
    let mut out = Vec::new();
    let n = scene.edge_count();
    if ids.len() != n {
        out.push(Mismatch::EdgeCount {
            map: ids.len(),
            scene: n,
        });
    }
    let mut edge_of: HashMap<u64, usize> = HashMap::new();
    for (k, &id) in ids.iter().enumerate() {
        if let Some(&j) = edge_of.get(&id) {
            out.push(Mismatch::DuplicateId { id, edges: [j, k] });
        } else {
            edge_of.insert(id, k);
        }
    }
    for (k, &id) in ids.iter().enumerate() {
        if !mesh.modules.contains_key(&id) {
            out.push(Mismatch::NotInMesh { edge: k, id });
        }
    }
    for id in mesh.modules.keys() {
        if !edge_of.contains_key(id) {
            out.push(Mismatch::NotInScene { id: *id });
        }
    }
    let edges = scene.topology().edges();
    let mut seen = HashSet::new();
    for (a, b) in mesh.links() {
        let (Some(&ea), Some(&eb)) = (edge_of.get(&a.0), edge_of.get(&b.0)) else {
            continue;
        };
        if ea >= edges.len() || eb >= edges.len() || !seen.insert((a.min(b), a.max(b))) {
            continue;
        }
        let va = edges[ea].vertices;
        if !va.iter().any(|v| edges[eb].vertices.contains(v)) {
            out.push(Mismatch::CableNotInScene {
                a,
                b,
                edges: [ea, eb],
            });
        }
    }
    out
}

/// Modules matched to scene edges: the frame order and each module's direction.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Assignment {
    /// Module ID per scene edge (`None`: no module found for it).
    pub ids: Vec<Option<u64>>,
    /// Per scene edge: the module is installed the other way round (its end a at the edge's
    /// second vertex, so its side a is the edge's side b).
    pub reversed: Vec<bool>,
}

impl Assignment {
    /// The frame order for [`crate::Bridge::next_frame`]: the module ID of each edge, `None`
    /// where no module was found for it (an ID of 0 is a module's like any other).
    pub fn order(&self) -> Vec<Option<u64>> {
        self.ids.clone()
    }
}

/// The result of [`match_topology`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopologyMatch {
    /// The chosen assignment.
    pub assignment: Assignment,
    /// Cable ends (module, port) of the mesh that are where the scene puts them.
    pub agreeing: usize,
    /// Cable ends in the mesh.
    pub cable_ends: usize,
    /// Every disagreement; [`Mismatch::Ambiguous`] first when other assignments fit as well.
    pub mismatches: Vec<Mismatch>,
}

impl TopologyMatch {
    /// True when every module has an edge, every edge a module, every cable is where the
    /// scene puts it and no other assignment fits as well.
    pub fn is_exact(&self) -> bool {
        self.mismatches.is_empty()
    }

    /// True when other assignments fit as well as the chosen one.
    pub fn is_ambiguous(&self) -> bool {
        matches!(self.mismatches.first(), Some(Mismatch::Ambiguous { .. }))
    }
}

/// What [`match_topology`] may use beyond the cabling.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MatchOptions {
    /// The scene edge of the relay module, when known (for `meshtwin simulate`, its
    /// `--relay`); it removes the symmetries that move that edge.
    pub relay_edge: Option<usize>,
    /// Candidate assignments scored before the search gives up looking for equally good
    /// ones (0 = no limit). Every seed costs one pass over the mesh.
    pub max_seeds: usize,
}

/// The wing index of `f` that is `e` (the port of `f`'s module facing `e`, unreversed).
fn back_wing(edges: &[Edge], f: usize, e: usize) -> Option<usize> {
    edges[f].wings.iter().position(|w| *w == Some(e))
}

/// Port `p` of a module on edge `e` installed `reversed` lies on this wing.
fn wing_of_port(p: usize, reversed: bool) -> usize {
    if reversed { p ^ 2 } else { p }
}

/// The mesh as dense tables: module IDs, and per module and port the far module index and
/// port.
struct Dense {
    ids: Vec<u64>,
    ports: Vec<[Option<(usize, u8)>; UART_PORTS]>,
    relay: Option<usize>,
}

impl Dense {
    fn new(mesh: &MeshMap) -> Self {
        let ids: Vec<u64> = mesh.modules.keys().copied().collect();
        let index: HashMap<u64, usize> = ids.iter().enumerate().map(|(i, id)| (*id, i)).collect();
        let ports = ids
            .iter()
            .map(|id| {
                let t = &mesh.modules[id].neighbours;
                std::array::from_fn(|p| {
                    t.ports[p].and_then(|n| {
                        index
                            .get(&n.id)
                            .map(|&j| (j, n.port))
                            .filter(|&(_, q)| (q as usize) < UART_PORTS)
                    })
                })
            })
            .collect();
        let relay = index.get(&mesh.relay).copied();
        Dense { ids, ports, relay }
    }

    fn cable_ends(&self) -> usize {
        self.ports.iter().flatten().flatten().count()
    }
}

/// Placement of modules: module index -> (edge, reversed).
type Placed = Vec<Option<(usize, bool)>>;

/// Branch points explored when a growth stalls on a cable whose port fits neither
/// direction of its far module (2 to this power growths at most per seed).
const MAX_BRANCHES: usize = 6;

/// A heap entry: (more than one cable, votes, (module, edge) lowest first, reversed).
type Vote = (bool, u32, std::cmp::Reverse<(usize, usize)>, bool);

/// A candidate assignment being grown by votes.
#[derive(Clone)]
struct Growth<'a> {
    d: &'a Dense,
    edges: &'a [Edge],
    at: Placed,
    taken: Vec<bool>,
    votes: HashMap<(usize, usize, bool), u32>,
    // Max-heap: modules with more than one cable first (a module on one cable votes for
    // nothing, and one wrong cable places it anywhere), then the most votes, then the lowest
    // module and edge (deterministic).
    heap: BinaryHeap<Vote>,
    // Far modules a placed module's cable puts on a wing edge, but whose port fits neither
    // direction there (a swapped plug): where to branch when the votes run out.
    weak: Vec<(usize, usize)>,
}

impl<'a> Growth<'a> {
    fn new(d: &'a Dense, edges: &'a [Edge]) -> Self {
        Growth {
            d,
            edges,
            at: vec![None; d.ids.len()],
            taken: vec![false; edges.len()],
            votes: HashMap::new(),
            heap: BinaryHeap::new(),
            weak: Vec::new(),
        }
    }

    /// Places the modules of `start` (the relay alone, or a trusted core) and casts their
    /// votes.
    fn start(mut self, start: &[(usize, usize, bool)]) -> Self {
        for &(m, e, rev) in start {
            if self.at[m].is_none() && !self.taken[e] {
                self.at[m] = Some((e, rev));
                self.taken[e] = true;
            }
        }
        for &(m, e, rev) in start {
            if self.at[m] == Some((e, rev)) {
                self.place(m, e, rev);
            }
        }
        self
    }

    fn place(&mut self, m: usize, e: usize, rev: bool) {
        self.at[m] = Some((e, rev));
        self.taken[e] = true;
        for p in 0..UART_PORTS {
            let Some((y, q)) = self.d.ports[m][p] else {
                continue;
            };
            if self.at[y].is_some() {
                continue;
            }
            let Some(f) = self.edges[e].wings[wing_of_port(p, rev)] else {
                continue;
            };
            if self.taken[f] {
                continue;
            }
            let Some(w) = back_wing(self.edges, f, e) else {
                continue;
            };
            let rev_y = if q as usize == w {
                false
            } else if q as usize == w ^ 2 {
                true
            } else {
                self.weak.push((y, f));
                continue;
            };
            let v = self.votes.entry((y, f, rev_y)).or_insert(0);
            *v += 1;
            let many = self.d.ports[y].iter().flatten().count() > 1;
            self.heap.push((many, *v, std::cmp::Reverse((y, f)), rev_y));
        }
    }

    /// Places modules by the most votes until none is left.
    fn run(&mut self) {
        while let Some((_, v, std::cmp::Reverse((y, f)), rev)) = self.heap.pop() {
            if self.at[y].is_some() || self.taken[f] || self.votes.get(&(y, f, rev)) != Some(&v) {
                continue;
            }
            self.place(y, f, rev);
        }
    }

    /// A stalled growth's next branch point: an unplaced module a cable puts on a free edge.
    fn branch(&mut self) -> Option<(usize, usize)> {
        while let Some((y, f)) = self.weak.pop() {
            if self.at[y].is_none() && !self.taken[f] {
                return Some((y, f));
            }
        }
        None
    }
}

/// Runs `g` to its end; where it stalls on a plug that fits neither direction, tries both
/// (up to [`MAX_BRANCHES`] deep) and keeps the assignment that explains the most.
fn explore(mut g: Growth<'_>, depth: usize) -> (usize, Placed) {
    g.run();
    if depth < MAX_BRANCHES
        && let Some((y, f)) = g.branch()
    {
        let mut best: Option<(usize, Placed)> = None;
        for rev in [false, true] {
            let mut h = g.clone();
            h.place(y, f, rev);
            let r = explore(h, depth + 1);
            let placed = |p: &Placed| p.iter().flatten().count();
            if best
                .as_ref()
                .is_none_or(|(s, b)| (r.0, placed(&r.1)) > (*s, placed(b)))
            {
                best = Some(r);
            }
        }
        if let Some(b) = best {
            return b;
        }
    }
    let s = score(g.d, g.edges, &g.at);
    (s, g.at)
}

/// Per module, how many of its cable ends are where the scene puts them under `at`, and
/// how many cables it has.
fn agreement(d: &Dense, edges: &[Edge], at: &[Option<(usize, bool)>]) -> Vec<(usize, usize)> {
    let mut module_of: HashMap<usize, usize> = HashMap::new();
    for (m, a) in at.iter().enumerate() {
        if let Some((e, _)) = a {
            module_of.insert(*e, m);
        }
    }
    at.iter()
        .enumerate()
        .map(|(m, a)| {
            let cables = d.ports[m].iter().flatten().count();
            let Some((e, rev)) = *a else {
                return (0, cables);
            };
            let good = (0..UART_PORTS)
                .filter(|&p| {
                    let Some((y, q)) = d.ports[m][p] else {
                        return false;
                    };
                    let Some(f) = edges[e].wings[wing_of_port(p, rev)] else {
                        return false;
                    };
                    if module_of.get(&f) != Some(&y) {
                        return false;
                    }
                    let (Some((_, rev_y)), Some(w)) = (at[y], back_wing(edges, f, e)) else {
                        return false;
                    };
                    wing_of_port(q as usize, rev_y) == w
                })
                .count();
            (good, cables)
        })
        .collect()
}

/// Cable ends that are where the scene puts them under `at`.
fn score(d: &Dense, edges: &[Edge], at: &[Option<(usize, bool)>]) -> usize {
    agreement(d, edges, at).iter().map(|(g, _)| g).sum()
}

/// Grows a candidate from `seed`; when some cables disagree, grows it again from the seed and
/// the core of modules whose every cable (two or more) agrees (a wrong cable met early can have placed a
/// module by its one vote; from the core, the right votes come first), while that explains
/// more.
fn candidate(
    d: &Dense,
    edges: &[Edge],
    seed: (usize, usize, bool),
    cable_ends: usize,
) -> (usize, Placed) {
    let (mut s, mut at) = explore(Growth::new(d, edges).start(&[seed]), 0);
    for _ in 0..3 {
        if s == cable_ends {
            break;
        }
        let agree = agreement(d, edges, &at);
        // The seed is the candidate's hypothesis: it stays, even when its cables disagree.
        let mut core = vec![seed];
        core.extend(at.iter().enumerate().filter_map(|(m, a)| {
            let (e, rev) = (*a)?;
            let (good, cables) = agree[m];
            // One cable that agrees is weak evidence: a module on one wrong cable agrees
            // with it wherever it went.
            (m != seed.0 && cables > 1 && good == cables).then_some((m, e, rev))
        }));
        let (t, next) = explore(Growth::new(d, edges).start(&core), 0);
        if t <= s {
            break;
        }
        (s, at) = (t, next);
    }
    complete(d, edges, s, at)
}

/// Modules with a disagreeing cable, above which [`repair`] does not try (a candidate that
/// wrong is a wrong seed, not a wrong cable).
const MAX_REPAIR: usize = 16;

/// Local repair of a nearly right candidate: among the modules with a disagreeing cable, the
/// exchange of two (in any directions) or the turn of one that explains the most more cable
/// ends, until none does. A greedy growth can settle with two neighbours of a wrong cable in
/// each other's places.
fn repair(d: &Dense, edges: &[Edge], mut s: usize, mut at: Placed) -> (usize, Placed) {
    for _ in 0..MAX_REPAIR {
        let agree = agreement(d, edges, &at);
        let bad: Vec<usize> = (0..at.len())
            .filter(|&m| at[m].is_some() && agree[m].0 < agree[m].1)
            .collect();
        if bad.is_empty() || bad.len() > MAX_REPAIR {
            break;
        }
        let mut best: Option<(usize, Placed)> = None;
        let mut offer = |t: usize, next: Placed| {
            if t > best.as_ref().map_or(s, |b| b.0) {
                best = Some((t, next));
            }
        };
        for (k, &x) in bad.iter().enumerate() {
            let Some((ex, rx)) = at[x] else { continue };
            let mut next = at.clone();
            next[x] = Some((ex, !rx));
            offer(score(d, edges, &next), next);
            for &y in &bad[k + 1..] {
                let Some((ey, _)) = at[y] else { continue };
                for (r1, r2) in [(false, false), (false, true), (true, false), (true, true)] {
                    let mut next = at.clone();
                    next[x] = Some((ey, r1));
                    next[y] = Some((ex, r2));
                    offer(score(d, edges, &next), next);
                }
            }
        }
        match best {
            Some((t, next)) => (s, at) = (t, next),
            None => break,
        }
    }
    (s, at)
}

/// Modules left over that [`complete`] places by trying every way.
const MAX_LEFT: usize = 3;

/// When as many modules as edges are left, and few (modules whose every cable is wrong: a
/// relay or an end module on its one cable, swapped), they go where they explain the most,
/// trying every placement and direction: the completion, not a guess among free edges.
fn complete(d: &Dense, edges: &[Edge], s: usize, at: Placed) -> (usize, Placed) {
    let left: Vec<usize> = (0..at.len()).filter(|&m| at[m].is_none()).collect();
    let mut taken = vec![false; edges.len()];
    for (e, _) in at.iter().flatten() {
        taken[*e] = true;
    }
    let free: Vec<usize> = (0..edges.len()).filter(|&e| !taken[e]).collect();
    if left.is_empty() || left.len() != free.len() || left.len() > MAX_LEFT {
        return (s, at);
    }
    let mut perms = Vec::new();
    permute(&mut (0..free.len()).collect(), 0, &mut perms);
    let mut best: Option<(usize, Placed)> = None;
    for perm in perms {
        for dirs in 0..(1u32 << left.len()) {
            let mut next = at.clone();
            for (k, &m) in left.iter().enumerate() {
                next[m] = Some((free[perm[k]], dirs & (1 << k) != 0));
            }
            let t = score(d, edges, &next);
            if best.as_ref().is_none_or(|b| t > b.0) {
                best = Some((t, next));
            }
        }
    }
    best.unwrap_or((s, at))
}

/// Every permutation of `v[k..]` after `v[..k]`, into `out`.
fn permute(v: &mut Vec<usize>, k: usize, out: &mut Vec<Vec<usize>>) {
    if k == v.len() {
        out.push(v.clone());
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, out);
        v.swap(k, i);
    }
}

/// Candidates kept for [`repair`] besides the best.
const NEAR: usize = 4;

/// The candidates so far: every one that explains the most cable ends (then places the most
/// modules), for the ambiguity report, and the [`NEAR`] best distinct ones, for repair.
#[derive(Default)]
struct Pool {
    best: Vec<(usize, Placed)>,
    near: Vec<(usize, Placed)>,
}

fn key(s: usize, at: &Placed) -> (usize, usize) {
    (s, at.iter().flatten().count())
}

impl Pool {
    fn consider(&mut self, s: usize, at: Placed) {
        let k = key(s, &at);
        if !self.near.iter().any(|(_, b)| *b == at) {
            self.near.push((s, at.clone()));
            self.near
                .sort_by_key(|(s, b)| std::cmp::Reverse(key(*s, b)));
            self.near.truncate(NEAR);
        }
        match self.best.first().map(|(bs, bat)| key(*bs, bat).cmp(&k)) {
            Some(std::cmp::Ordering::Greater) => {}
            Some(std::cmp::Ordering::Equal) => {
                if !self.best.iter().any(|(_, b)| *b == at) {
                    self.best.push((s, at));
                }
            }
            _ => self.best = vec![(s, at)],
        }
    }

    fn perfect(&self, cable_ends: usize, modules: usize, edge_count: usize) -> bool {
        self.best.first().is_some_and(|(s, at)| {
            *s == cable_ends && modules == edge_count && at.iter().all(|a| a.is_some())
        })
    }
}

fn assignment_of(at: &[Option<(usize, bool)>], d: &Dense, edge_count: usize) -> Assignment {
    let mut ids = vec![None; edge_count];
    let mut reversed = vec![false; edge_count];
    for (m, a) in at.iter().enumerate() {
        if let Some((e, rev)) = *a {
            ids[e] = Some(d.ids[m]);
            reversed[e] = rev;
        }
    }
    Assignment { ids, reversed }
}

/// Matches the enumerated `mesh` to the `scene`'s edges by the structure of the cabling alone
/// (for modules whose IDs are in no ID map), under the cabling convention of this module.
///
/// The relay module is placed on each candidate edge (only `relay_edge` when given) in both
/// directions, and the assignment grown from it: each placed module's cables vote for where
/// their far modules must be (edge and direction), and the unplaced module with the most
/// votes is placed next, so a wrong cable is outvoted by the right ones around it. Each
/// candidate is scored by the cable ends it explains; the best is returned with every
/// mismatch ([`check_cabling`]), and with [`Mismatch::Ambiguous`] first when other candidates
/// score as well (a symmetry of the scene the relay's position does not break: the mesh alone
/// cannot say which is right). Candidates whose relay edge has as many wings as the relay has
/// cables are tried first; the others only when none of those is exact.
///
/// Safeguards against wrong cables: a growth that stalls on a plug fitting neither direction
/// tries both; modules on one cable are placed last; when the best candidate leaves the
/// relay's own cable unexplained (or misses more than four cable ends), the relay's
/// neighbours are tried as seeds too; each candidate is grown again from its core of modules
/// whose two or more cables all agree and completed (the last few modules tried in every free
/// place), and the best few are repaired (two modules exchanged or one turned where that
/// explains more). It remains a heuristic: `docs/bridge.md` gives how often it finds the truth.
pub fn match_topology(mesh: &MeshMap, scene: &Scene, options: MatchOptions) -> TopologyMatch {
    let edges = scene.topology().edges();
    let d = Dense::new(mesh);
    let cable_ends = d.cable_ends();
    let empty = || TopologyMatch {
        assignment: Assignment {
            ids: vec![None; edges.len()],
            reversed: vec![false; edges.len()],
        },
        agreeing: 0,
        cable_ends,
        mismatches: check_cabling(
            &Assignment {
                ids: vec![None; edges.len()],
                reversed: vec![false; edges.len()],
            },
            mesh,
            scene,
        ),
    };
    let Some(relay) = d.relay else {
        return empty();
    };
    if options.relay_edge.is_some_and(|e| e >= edges.len()) {
        return empty();
    }
    let relay_degree = d.ports[relay].iter().flatten().count();
    let candidates: Vec<usize> = match options.relay_edge {
        Some(e) if e < edges.len() => vec![e],
        Some(_) => Vec::new(),
        None => (0..edges.len()).collect(),
    };
    let (first, rest): (Vec<usize>, Vec<usize>) = candidates
        .into_iter()
        .partition(|&e| edges[e].wings.iter().flatten().count() == relay_degree);
    let mut pool = Pool::default();
    let perfect = |pool: &Pool| pool.perfect(cable_ends, d.ids.len(), edges.len());
    let mut tried = 0usize;
    for group in [first, rest] {
        if perfect(&pool) {
            break;
        }
        for &e in &group {
            for rev in [false, true] {
                if options.max_seeds > 0 && tried >= options.max_seeds {
                    break;
                }
                tried += 1;
                let (s, at) = candidate(&d, edges, (relay, e, rev), cable_ends);
                pool.consider(s, at);
            }
        }
    }
    // The relay's own cables can be the wrong ones (a relay on one cable, swapped): then no
    // growth from it is right. Seeds on its cabled neighbours, on any edge, find the rest;
    // a given relay edge must then hold the relay.
    // Only when the best so far leaves the relay's cable unexplained, or more cable ends than
    // one swapped pair of plugs moves (four): these seeds cost as much again per cable of
    // the relay.
    let doubtful = pool.best.first().is_none_or(|(s, at)| {
        let agree = agreement(&d, edges, at);
        at[relay].is_none() || agree[relay].0 < agree[relay].1 || cable_ends - *s > 4
    });
    if !perfect(&pool) && doubtful {
        let neighbours: Vec<usize> = d.ports[relay].iter().flatten().map(|(m, _)| *m).collect();
        for &x in &neighbours {
            for e in 0..edges.len() {
                for rev in [false, true] {
                    if options.max_seeds > 0 && tried >= options.max_seeds {
                        break;
                    }
                    tried += 1;
                    let (s, at) = candidate(&d, edges, (x, e, rev), cable_ends);
                    if let Some(r) = options.relay_edge
                        && at[relay].is_some_and(|(e, _)| e != r)
                    {
                        continue;
                    }
                    pool.consider(s, at);
                }
            }
        }
    }
    // The nearly right candidates repaired (two modules in each other's places).
    if !perfect(&pool) {
        let near = std::mem::take(&mut pool.near);
        for (s, at) in near {
            let (s, at) = repair(&d, edges, s, at);
            if let Some(r) = options.relay_edge
                && at[relay].is_some_and(|(e, _)| e != r)
            {
                continue;
            }
            pool.consider(s, at);
        }
    }
    let best = pool.best;
    let Some((agreeing, at)) = best.first().cloned() else {
        return empty();
    };
    let assignment = assignment_of(&at, &d, edges.len());
    let mut mismatches = Vec::new();
    if best.len() > 1 {
        let mut doubt = std::collections::BTreeSet::new();
        for (_, other) in &best[1..] {
            let o = assignment_of(other, &d, edges.len());
            for e in 0..edges.len() {
                if o.ids[e] != assignment.ids[e] || o.reversed[e] != assignment.reversed[e] {
                    doubt.insert(e);
                }
            }
        }
        mismatches.push(Mismatch::Ambiguous {
            alternatives: best.len() - 1,
            edges: doubt.into_iter().collect(),
        });
    }
    mismatches.extend(check_cabling(&assignment, mesh, scene));
    TopologyMatch {
        assignment,
        agreeing,
        cable_ends,
        mismatches,
    }
}

/// Every port-level disagreement between the `mesh` and the `scene` under `assignment`:
/// edges without a module ([`Mismatch::NoModule`]), modules in no edge
/// ([`Mismatch::NotInScene`]), cables that reach another module or port than the scene says
/// ([`Mismatch::WrongCable`], reported from each end) and empty ports where the scene puts a
/// matched module ([`Mismatch::MissingCable`]).
pub fn check_cabling(assignment: &Assignment, mesh: &MeshMap, scene: &Scene) -> Vec<Mismatch> {
    let edges = scene.topology().edges();
    let mut out = Vec::new();
    let mut edge_of: HashMap<u64, (usize, bool)> = HashMap::new();
    for (e, id) in assignment.ids.iter().enumerate().take(edges.len()) {
        match id {
            Some(id) if mesh.modules.contains_key(id) => {
                edge_of.insert(
                    *id,
                    (e, assignment.reversed.get(e).copied().unwrap_or(false)),
                );
            }
            Some(id) => out.push(Mismatch::NotInMesh { edge: e, id: *id }),
            None => out.push(Mismatch::NoModule { edge: e }),
        }
    }
    for id in mesh.modules.keys() {
        if !edge_of.contains_key(id) {
            out.push(Mismatch::NotInScene { id: *id });
        }
    }
    // What the scene puts at port p of the module on edge e: the wing edge and, when a
    // module is matched to it, that module and its port facing back.
    let expected = |e: usize, rev: bool, p: usize| -> Option<(usize, Option<(u64, u8)>)> {
        let f = edges[e].wings[wing_of_port(p, rev)]?;
        let far = assignment.ids.get(f).copied().flatten().and_then(|id| {
            let (_, rev_f) = *edge_of.get(&id)?;
            let w = back_wing(edges, f, e)?;
            Some((id, wing_of_port(w, rev_f) as u8))
        });
        Some((f, far))
    };
    for (id, m) in &mesh.modules {
        let Some(&(e, rev)) = edge_of.get(id) else {
            continue;
        };
        for p in 0..UART_PORTS {
            let actual = m.neighbours.ports[p].map(|n| (n.id, n.port));
            let want = expected(e, rev, p);
            match (actual, want) {
                (Some(a), Some((_, Some(w)))) if a == w => {}
                (Some((fid, fp)), want) => out.push(Mismatch::WrongCable {
                    at: (*id, p as u8),
                    edge: e,
                    far: (fid, fp, edge_of.get(&fid).map(|x| x.0)),
                    expected: want,
                }),
                (None, Some((f, Some(w)))) => out.push(Mismatch::MissingCable {
                    at: (*id, p as u8),
                    edge: e,
                    expected: (f, w),
                }),
                (None, _) => {}
            }
        }
    }
    out
}

/// The directions of the modules of an ID map (entry `k` = the module of scene edge `k`),
/// each chosen to agree with the most of its cables, and then [`check_cabling`]: every port
/// that disagrees with the scene, after a cable was swapped for example.
pub fn check_cabling_with_ids(
    ids: &[u64],
    mesh: &MeshMap,
    scene: &Scene,
) -> (Assignment, Vec<Mismatch>) {
    let edges = scene.topology().edges();
    let ids: Vec<Option<u64>> = (0..edges.len()).map(|e| ids.get(e).copied()).collect();
    let edge_of: HashMap<u64, usize> = ids
        .iter()
        .enumerate()
        .filter_map(|(e, id)| id.map(|id| (id, e)))
        .collect();
    let reversed = (0..edges.len())
        .map(|e| {
            let Some(m) = ids[e].and_then(|id| mesh.modules.get(&id)) else {
                return false;
            };
            let agree = |rev: bool| {
                (0..UART_PORTS)
                    .filter(|&p| {
                        let (Some(n), Some(f)) =
                            (m.neighbours.ports[p], edges[e].wings[wing_of_port(p, rev)])
                        else {
                            return false;
                        };
                        edge_of.get(&n.id) == Some(&f)
                    })
                    .count()
            };
            agree(true) > agree(false)
        })
        .collect();
    let a = Assignment { ids, reversed };
    let m = check_cabling(&a, mesh, scene);
    (a, m)
}
