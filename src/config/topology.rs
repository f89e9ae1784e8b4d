//! Who follows whom: rover ids, specs and the validated tree of the convoy (`[convoy]` or
//! `[[rover]]`), with the default layout of ports and starting poses.
use super::check::{at_most, finite, port, positive};
use super::model::SimMode;
use super::raw::{RawConvoy, RawRover, RawSlot};
use super::Invalid;
use crate::control::Slot;

/// Index of a rover in `Topology::rovers`; the root (the Leader) is always 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct RoverId(pub usize);

impl RoverId {
    /// The root of every topology: the Leader.
    pub const LEADER: RoverId = RoverId(0);
}

/// Starting pose of a rover: position (x, z) and compass heading in degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartPose {
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RoverSpec {
    pub id: RoverId,
    pub name: String,
    /// The rover this one follows; `None` only for the Leader.
    pub follows: Option<RoverId>,
    /// Channel port; 0 asks the embedded simulator for an ephemeral port.
    pub port: u16,
    pub start: StartPose,
    /// A place in a formation, measured along the leader's path; `None`: the plain chain
    /// distance (the band's optimal distance behind the leader, wherever it is).
    pub slot: Option<Slot>,
    /// `[[rover]] standby = true`: the simulator has it, parked, but no Supervisor drives it
    /// until it joins (`convoy ctl join`). Standby rovers come after the convoy's rovers
    /// and follow nobody.
    pub standby: bool,
}

/// Rovers in an order where every rover comes after the one it follows.
#[derive(Debug, Clone, PartialEq)]
pub struct Topology {
    pub rovers: Vec<RoverSpec>,
}

impl Topology {
    pub fn leader(&self) -> &RoverSpec {
        &self.rovers[0]
    }
    pub fn get(&self, id: RoverId) -> &RoverSpec {
        &self.rovers[id.0]
    }
    /// Every rover's name, comma-separated, for errors that name what there is.
    pub fn names(&self) -> String {
        let names: Vec<&str> = self.rovers.iter().map(|r| r.name.as_str()).collect();
        names.join(", ")
    }

    pub fn by_name(&self, name: &str) -> Option<&RoverSpec> {
        self.rovers.iter().find(|r| r.name == name)
    }
    /// Every rover but the Leader and the standby rovers, parents before children.
    pub fn followers(&self) -> impl Iterator<Item = &RoverSpec> {
        self.rovers.iter().skip(1).filter(|r| !r.standby)
    }
    /// The rovers the simulator has but no Supervisor drives at the start.
    pub fn standby(&self) -> impl Iterator<Item = &RoverSpec> {
        self.rovers.iter().filter(|r| r.standby)
    }
    /// The rovers that follow `id` directly, in declaration order.
    pub fn children(&self, id: RoverId) -> impl Iterator<Item = &RoverSpec> {
        self.rovers.iter().filter(move |r| r.follows == Some(id))
    }
    /// How many hops from the Leader.
    pub fn depth(&self, id: RoverId) -> usize {
        let mut depth = 0;
        let mut cur = self.get(id);
        while let Some(parent) = cur.follows {
            depth += 1;
            cur = self.get(parent);
        }
        depth
    }
}

/// Followers of the built-in convoy (without `[convoy]` or `[[rover]]`, or `[convoy]`
/// without `followers`): the 4-follower chain that `config/convoy.toml` ships.
pub const DEFAULT_FOLLOWERS: usize = 4;
/// Default spacing between starting positions, as between Leader and Rover in Unity.
const START_SPACING: f64 = 14.03;
/// How far right of the convoy's line a standby rover parks: the side lane a joiner
/// comes up in (`supervisor::maneuver::SIDE_LANE`), clear of the rovers it passes.
const PARK_LATERAL: f64 = 5.0;
/// Lateral spacing between siblings of a tree at the start.
const SIBLING_SPACING: f64 = 6.0;

pub(super) fn rover_name_ok(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && name != "World"
}

/// Default names of an N-follower chain, as in the original convoy.
pub fn chain_names(leader: &str, followers: usize) -> Vec<String> {
    let mut names = vec![leader.to_string()];
    for i in 1..=followers {
        names.push(if i == 1 {
            "Rover".to_string()
        } else {
            format!("Follower{i}")
        });
    }
    names
}

/// Slots whose places in a straight formation are closer than this are refused, units:
/// twice the rover's footprint, 2 x 2.5 (its length, `sim::contact::Footprint::UNITY`;
/// tests/formation.rs keeps the two in step). Closer than that, two rovers that each
/// hold their slot to within the band touch.
pub const SLOT_CLEARANCE: f64 = 5.0;
/// Longest `behind` of a slot, units: the path history keeps that much of the leader's path.
pub const MAX_SLOT_BEHIND: f64 = 500.0;
/// Widest `lateral` of a slot, units.
pub const MAX_SLOT_LATERAL: f64 = 100.0;

/// `rover[i].slot`: `behind` given, finite and positive; `lateral` finite (0 if absent).
fn slot(key: &str, raw: &RawSlot) -> Result<Slot, Invalid> {
    let behind = raw.behind.ok_or_else(|| {
        Invalid::new(
            format!("{key}.behind"),
            "(missing)",
            "a slot needs `behind`: units of arc length back along the leader's path",
        )
    })?;
    let behind = at_most(
        &format!("{key}.behind"),
        positive(&format!("{key}.behind"), Some(behind), 0.0)?,
        MAX_SLOT_BEHIND,
        " (units)",
    )?;
    let lateral = finite(&format!("{key}.lateral"), raw.lateral, 0.0)?;
    if lateral.abs() > MAX_SLOT_LATERAL {
        return Err(Invalid::new(
            format!("{key}.lateral"),
            lateral,
            format!("must be within +-{MAX_SLOT_LATERAL} (units, positive to the right)"),
        ));
    }
    Ok(Slot { behind, lateral })
}

/// How a rover's place is shown in an error.
fn place_of(t: &Topology, id: usize, optimal: f64) -> String {
    let r = &t.rovers[id];
    match (r.follows, r.slot) {
        (None, _) => format!("{} (the Leader)", r.name),
        (Some(p), Some(s)) => format!(
            "{}'s slot {{ behind = {}, lateral = {} }} of {}",
            r.name, s.behind, s.lateral, t.rovers[p.0].name
        ),
        (Some(p), None) => format!(
            "{} ({optimal} behind {}, the chain distance)",
            r.name, t.rovers[p.0].name
        ),
    }
}

/// Refuses slots that put two rovers closer than [`SLOT_CLEARANCE`]: every rover's place
/// in a straight formation (a follower without a slot at the optimal distance straight
/// behind its leader), compared over every pair of which at least one has a slot. Pairs
/// of plain chain followers are left alone, as they always were.
fn slots_apart(t: &Topology, raw_index: &[usize], optimal: f64) -> Result<(), Invalid> {
    let mut place: Vec<(f64, f64)> = Vec::with_capacity(t.rovers.len());
    for r in &t.rovers {
        place.push(match r.follows {
            // Parked apart; it joins at the chain distance, never into a slot.
            None if r.standby => (f64::INFINITY, f64::INFINITY),
            None => (0.0, 0.0),
            Some(p) => {
                let (dx, dz) = r.slot.map_or((0.0, -optimal), |s| s.nominal_offset());
                (place[p.0].0 + dx, place[p.0].1 + dz)
            }
        });
    }
    for j in 1..t.rovers.len() {
        for i in 0..j {
            let (a, b) = (&t.rovers[i], &t.rovers[j]);
            if a.slot.is_none() && b.slot.is_none() {
                continue;
            }
            let d = (place[i].0 - place[j].0).hypot(place[i].1 - place[j].1);
            if d < SLOT_CLEARANCE {
                // Named by the one with a slot (the later one if both have).
                let k = if b.slot.is_some() { j } else { i };
                let s = t.rovers[k].slot.unwrap_or(Slot {
                    behind: 0.0,
                    lateral: 0.0,
                });
                let other = if k == j { i } else { j };
                return Err(Invalid::new(
                    format!("rover[{}].slot", raw_index[k]),
                    format!("{{ behind = {}, lateral = {} }}", s.behind, s.lateral),
                    format!(
                        "puts {} {d:.2} units from {} in a straight formation; places must be at least {SLOT_CLEARANCE} units apart (twice the rover's 2.5-unit footprint)",
                        place_of(t, k, optimal),
                        place_of(t, other, optimal)
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// `[convoy]` or `[[rover]]`: names checked and resolved to ids, one Leader, no cycle,
/// ports and starting poses laid out, slots checked (each alone, then that no two places
/// overlap at the band's `optimal` distance).
pub(super) fn topology(
    convoy: Option<RawConvoy>,
    rovers: Option<Vec<RawRover>>,
    base_port: u16,
    shared_port: bool,
    mode: SimMode,
    optimal: f64,
) -> Result<Topology, Invalid> {
    let raw_rovers: Vec<RawRover> = match (convoy, rovers) {
        (Some(_), Some(_)) => {
            return Err(Invalid::new(
                "convoy",
                "[convoy] and [[rover]]",
                "give either the [convoy] shorthand or a list of [[rover]], not both",
            ))
        }
        (None, Some(r)) => r,
        (c, None) => {
            let c = c.unwrap_or_default();
            let n = c.followers.unwrap_or(DEFAULT_FOLLOWERS as i64);
            if !(1..=1024).contains(&n) {
                return Err(Invalid::new(
                    "convoy.followers",
                    n,
                    "must be a whole number from 1 to 1024",
                ));
            }
            let leader = c.leader.unwrap_or_else(|| "Leader".into());
            let names = chain_names(&leader, n as usize);
            names
                .iter()
                .enumerate()
                .map(|(i, name)| RawRover {
                    name: Some(name.clone()),
                    follows: (i > 0).then(|| names[i - 1].clone()),
                    port: None,
                    start: None,
                    slot: None,
                    standby: None,
                })
                .collect()
        }
    };

    let standby: Vec<bool> = raw_rovers.iter().map(|r| r.standby == Some(true)).collect();
    for (i, r) in raw_rovers.iter().enumerate().filter(|(i, _)| standby[*i]) {
        if let Some(f) = &r.follows {
            return Err(Invalid::new(
                format!("rover[{i}].follows"),
                format!("{f:?}"),
                "a standby rover follows nobody until it joins (`convoy ctl join CONVOY NAME`); drop `follows` or `standby`",
            ));
        }
        if r.slot.is_some() {
            return Err(Invalid::new(
                format!("rover[{i}].slot"),
                "(a slot)",
                "a standby rover joins at the chain distance: drop `slot` or `standby`",
            ));
        }
    }
    let in_convoy = standby.iter().filter(|s| !**s).count();
    if in_convoy < 2 {
        return Err(Invalid::new(
            "rover",
            in_convoy,
            "needs a Leader and at least one follower",
        ));
    }
    let mut names: Vec<String> = Vec::with_capacity(raw_rovers.len());
    for (i, r) in raw_rovers.iter().enumerate() {
        let name = r.name.clone().ok_or_else(|| {
            Invalid::new(
                format!("rover[{i}].name"),
                "(missing)",
                "every rover needs a name",
            )
        })?;
        if !rover_name_ok(&name) {
            return Err(Invalid::new(
                format!("rover[{i}].name"),
                format!("{name:?}"),
                "must be 1-64 ASCII letters, digits, '_' or '-', and not \"World\"",
            ));
        }
        if names.contains(&name) {
            return Err(Invalid::new(
                format!("rover[{i}].name"),
                format!("{name:?}"),
                "is used by another rover: names must be unique",
            ));
        }
        names.push(name);
    }
    let mut parent: Vec<Option<usize>> = Vec::with_capacity(raw_rovers.len());
    for (i, r) in raw_rovers.iter().enumerate() {
        parent.push(match &r.follows {
            None => None,
            Some(f) => match names.iter().position(|n| n == f) {
                Some(p) if p == i => {
                    return Err(Invalid::new(
                        format!("rover[{i}].follows"),
                        format!("{f:?}"),
                        "a rover cannot follow itself",
                    ))
                }
                Some(p) => Some(p),
                None => {
                    return Err(Invalid::new(
                        format!("rover[{i}].follows"),
                        format!("{f:?}"),
                        format!("names no rover; known rovers: {}", names.join(", ")),
                    ))
                }
            },
        });
    }
    for (i, p) in parent.iter().enumerate() {
        if let Some(p) = *p {
            if standby[p] {
                return Err(Invalid::new(
                    format!("rover[{i}].follows"),
                    format!("{:?}", names[p]),
                    "is a standby rover, driven by nobody until it joins: follow a rover of the convoy",
                ));
            }
        }
    }
    let roots: Vec<usize> = (0..parent.len())
        .filter(|&i| parent[i].is_none() && !standby[i])
        .collect();
    if roots.len() != 1 {
        let which: Vec<&str> = roots.iter().map(|&i| names[i].as_str()).collect();
        return Err(Invalid::new(
            "rover.follows",
            if which.is_empty() {
                "(every rover follows another)".to_string()
            } else {
                which.join(", ")
            },
            if which.is_empty() {
                "there is a cycle: exactly one rover (the Leader) must have no `follows`"
                    .to_string()
            } else {
                "exactly one rover (the Leader) may have no `follows`".to_string()
            },
        ));
    }
    for (start, name) in names.iter().enumerate() {
        let mut seen = vec![false; parent.len()];
        let mut cur = start;
        while let Some(p) = parent[cur] {
            if seen[cur] {
                return Err(Invalid::new(
                    format!("rover[{start}].follows"),
                    format!("{name:?}"),
                    "is part of a cycle: following must lead back to the Leader",
                ));
            }
            seen[cur] = true;
            cur = p;
        }
    }

    // Order: breadth-first from the root, so parents come before children.
    let mut order = vec![roots[0]];
    let mut k = 0;
    while k < order.len() {
        let cur = order[k];
        for (i, p) in parent.iter().enumerate() {
            if *p == Some(cur) {
                order.push(i);
            }
        }
        k += 1;
    }
    order.extend((0..parent.len()).filter(|&i| standby[i]));
    let new_id = |old: usize| order.iter().position(|&o| o == old).unwrap_or(0);

    let mut specs: Vec<RoverSpec> = Vec::with_capacity(order.len());
    let mut used_ports: Vec<(u16, String)> = Vec::new();
    for (id, &old) in order.iter().enumerate() {
        let r = &raw_rovers[old];
        let default_port = if base_port == 0 || shared_port {
            base_port
        } else {
            base_port.checked_add(id as u16).ok_or_else(|| {
                Invalid::new(
                    "simulator.base_port",
                    base_port,
                    "is too high for this many rovers",
                )
            })?
        };
        let p = match r.port {
            Some(p) => port(&format!("rover[{old}].port"), p)?,
            None => default_port,
        };
        if p == 0 && mode == SimMode::External {
            return Err(Invalid::new(
                format!("rover[{old}].port"),
                0,
                "port 0 (ephemeral) only works with simulator.mode = \"embedded\"",
            ));
        }
        if p != 0 && !shared_port {
            if let Some((_, other)) = used_ports.iter().find(|(q, _)| *q == p) {
                return Err(Invalid::new(
                    format!("rover[{old}].port"),
                    p,
                    format!("is already used by {other}; set simulator.shared_port = true to put rovers on one channel"),
                ));
            }
        }
        used_ports.push((p, names[old].clone()));
        let follows = parent[old].map(|o| RoverId(new_id(o)));
        let slot = match (&r.slot, follows) {
            (None, _) => None,
            (Some(_), None) => {
                return Err(Invalid::new(
                    format!("rover[{old}].slot"),
                    format!("{:?}", names[old]),
                    "the Leader follows nobody, so it has no slot: give `slot` to followers",
                ))
            }
            (Some(s), Some(_)) => Some(slot(&format!("rover[{old}].slot"), s)?),
        };
        let start = match &r.start {
            Some(v) => {
                if v.len() != 2 && v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
                    return Err(Invalid::new(
                        format!("rover[{old}].start"),
                        format!("{v:?}"),
                        "must be [x, z] or [x, z, heading_deg] with finite numbers",
                    ));
                }
                StartPose {
                    x: v[0],
                    z: v[1],
                    heading_deg: v.get(2).copied().unwrap_or(0.0).rem_euclid(360.0),
                }
            }
            None if standby[old] => {
                // Parked on the line behind the convoy's last rover, one spacing further
                // back per standby rover before it, with room to close up when it joins.
                let tail = specs.iter().rfind(|s| !s.standby).map_or(
                    StartPose {
                        x: 1.0,
                        z: 14.96,
                        heading_deg: 0.0,
                    },
                    |s| s.start,
                );
                let back = START_SPACING * (1 + specs.iter().filter(|s| s.standby).count()) as f64;
                let h = tail.heading_deg.to_radians();
                StartPose {
                    x: tail.x - back * h.sin() + PARK_LATERAL * h.cos(),
                    z: tail.z - back * h.cos() - PARK_LATERAL * h.sin(),
                    heading_deg: tail.heading_deg,
                }
            }
            None => match follows {
                None => StartPose {
                    x: 1.0,
                    z: 14.96,
                    heading_deg: 0.0,
                },
                Some(pid) if slot.is_some() => {
                    // A slotted rover starts in its slot behind its leader's start.
                    let ps = specs[pid.0].start;
                    let (lateral, along) = slot.map_or((0.0, 0.0), |s| s.nominal_offset());
                    let h = ps.heading_deg.to_radians();
                    StartPose {
                        x: ps.x + along * h.sin() + lateral * h.cos(),
                        z: ps.z + along * h.cos() - lateral * h.sin(),
                        heading_deg: ps.heading_deg,
                    }
                }
                Some(pid) => {
                    let ps = specs[pid.0].start;
                    let sibling = specs.iter().filter(|s| s.follows == Some(pid)).count();
                    // Siblings alternate right and left of the line behind their leader.
                    let side = if sibling % 2 == 0 { 1.0 } else { -1.0 };
                    let lateral = side * SIBLING_SPACING * sibling.div_ceil(2) as f64;
                    let h = ps.heading_deg.to_radians();
                    StartPose {
                        x: ps.x - START_SPACING * h.sin() + lateral * h.cos(),
                        z: ps.z - START_SPACING * h.cos() - lateral * h.sin(),
                        heading_deg: ps.heading_deg,
                    }
                }
            },
        };
        specs.push(RoverSpec {
            id: RoverId(id),
            name: names[old].clone(),
            follows,
            port: p,
            start,
            slot,
            standby: standby[old],
        });
    }
    let topology = Topology { rovers: specs };
    slots_apart(&topology, &order, optimal)?;
    Ok(topology)
}
