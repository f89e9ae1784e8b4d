//! A SIGHUP reload's topology: the file's `[[rover]]` list diffed against a running
//! convoy's lineup, as the join and leave steps that reach it (the API's own), or why
//! join and leave cannot reach it. Pure: no lock, no socket.
use std::collections::BTreeMap;

use crate::config::{RoverId, Topology};
use crate::daemon::roster::Step;
use crate::supervisor::lineup::{Lineup, LineupError};

/// Why a file's topology cannot be reached from the running lineup by join and leave;
/// each names the rover and what was wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TopologyError {
    #[error("the Leader is {running:?} in the running convoy and {file:?} in the file: a new Leader takes a stop and a start")]
    Leader { running: String, file: String },
    #[error("{0:?} is not a rover of the running convoy (its simulator channel is set at start): a new rover takes a stop and a start")]
    NewRover(String),
    #[error(
        "{0:?}'s slot differs from the running convoy's: a formation slot takes a stop and a start"
    )]
    Slot(String),
    #[error("{rover:?} follows {leader:?} in the file, and so does {other:?}: a join goes to the back or into a chain link, never beside a rover (a branch takes a stop and a start)")]
    Branch {
        rover: String,
        leader: String,
        other: String,
    },
    #[error("{rover:?} follows {file:?} in the file, but would follow {would} after the file's joins and leaves: join and leave cannot re-order a running chain")]
    Unreachable {
        rover: String,
        file: String,
        would: String,
    },
    #[error("{0}")]
    Lineup(#[from] LineupError),
}

/// The steps that take `lineup` (a convoy started from `running`) to what `file` says:
/// every rover driven now that the file drops or parks (`standby`) leaves, every rover the
/// file has follow another that is not driven now joins `--after` that one (at the back
/// when it is the last rover; the rover that follows it makes room when the file has that
/// one follow the joiner), in the file's order, parents first. Empty when the lineup is already the file's.
pub fn steps(
    lineup: &Lineup,
    running: &Topology,
    file: &Topology,
) -> Result<Vec<Step>, TopologyError> {
    let leader = lineup.name(RoverId::LEADER);
    if file.leader().name != leader {
        return Err(TopologyError::Leader {
            running: leader.to_string(),
            file: file.leader().name.clone(),
        });
    }
    // Whom each rover follows in the file (by name; ids differ between the two files).
    let mut wants: BTreeMap<&str, &str> = BTreeMap::new();
    for r in file.followers() {
        let id = lineup
            .id_of(&r.name)
            .map_err(|_| TopologyError::NewRover(r.name.clone()))?;
        let was = running.by_name(&r.name).and_then(|s| s.slot);
        if r.slot != was && (lineup.driven(id) || r.slot.is_some()) {
            return Err(TopologyError::Slot(r.name.clone()));
        }
        let l = r.follows.map_or(leader, |l| file.get(l).name.as_str());
        wants.insert(r.name.as_str(), l);
    }
    for r in file.standby() {
        lineup
            .id_of(&r.name)
            .map_err(|_| TopologyError::NewRover(r.name.clone()))?;
    }
    let mut dry = lineup.clone();
    let mut out = Vec::new();
    // Leaves first: a joiner may take the place a leaver gives up.
    for (i, name) in lineup.names().iter().enumerate().skip(1) {
        if lineup.driven(RoverId(i)) && !wants.contains_key(name.as_str()) {
            let plan = dry.plan_leave(name, |_| false)?;
            dry.record_leave(plan);
            out.push(Step::Leave {
                rover: name.clone(),
            });
        }
    }
    // Joins, parents before children (the file's order is breadth-first from the Leader).
    for r in file.followers() {
        let id = dry.id_of(&r.name)?;
        if dry.driven(id) {
            continue;
        }
        let leader_name = wants[r.name.as_str()];
        let leader_id = dry.id_of(leader_name)?;
        // Always `--after` the file's leader, never "at the back": the same plan when it is
        // the last rover, and what the file says should an API call change the back first.
        match dry.children(leader_id)[..] {
            [] => {}
            [f] if wants.get(dry.name(f)) == Some(&r.name.as_str()) => {}
            [f, ..] => {
                return Err(TopologyError::Branch {
                    rover: r.name.clone(),
                    leader: leader_name.to_string(),
                    other: dry.name(f).to_string(),
                })
            }
        }
        let plan = dry.plan_join(&r.name, Some(leader_name), |_| false)?;
        dry.record_join(plan);
        out.push(Step::Join {
            rover: r.name.clone(),
            after: Some(leader_name.to_string()),
        });
    }
    // What join and leave cannot express (a rover moved within the chain) shows here.
    for (i, name) in dry.names().iter().enumerate().skip(1) {
        let now = dry
            .driven(RoverId(i))
            .then(|| dry.follows(RoverId(i)).map(|l| dry.name(l)))
            .flatten();
        let want = wants.get(name.as_str()).copied();
        if now != want {
            return Err(TopologyError::Unreachable {
                rover: name.clone(),
                file: want.unwrap_or("(nobody: not in the convoy)").to_string(),
                would: now.map_or("nobody (not in the convoy)".to_string(), |l| {
                    format!("{l:?}")
                }),
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A topology from `(name, follows)` pairs, the Leader first; `None` after the Leader
    /// is a standby rover.
    fn topo(rovers: &[(&str, Option<&str>)]) -> Topology {
        let mut text = String::new();
        for (i, (name, follows)) in rovers.iter().enumerate() {
            text += &format!("[[rover]]\nname = \"{name}\"\n");
            match follows {
                Some(f) => text += &format!("follows = \"{f}\"\n"),
                None if i > 0 => text += "standby = true\n",
                None => {}
            }
        }
        crate::config::parse(&text, "t.toml").unwrap().topology
    }

    fn running() -> Topology {
        topo(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("B", Some("A")),
            ("S", None),
            ("T", None),
        ])
    }

    fn join(rover: &str, after: Option<&str>) -> Step {
        Step::Join {
            rover: rover.into(),
            after: after.map(Into::into),
        }
    }

    fn leave(rover: &str) -> Step {
        Step::Leave {
            rover: rover.into(),
        }
    }

    fn diff(file: &[(&str, Option<&str>)]) -> Result<Vec<Step>, TopologyError> {
        let run = running();
        steps(&Lineup::new(&run), &run, &topo(file))
    }

    #[test]
    fn the_same_file_changes_nothing() {
        let run = running();
        assert_eq!(steps(&Lineup::new(&run), &run, &run), Ok(vec![]));
    }

    #[test]
    fn a_follower_added_joins_after_the_rover_the_file_names_and_one_behind_it_makes_room() {
        let d = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("B", Some("A")),
            ("S", Some("B")),
            ("T", None),
        ]);
        assert_eq!(d, Ok(vec![join("S", Some("B"))]));
        // B follows S in the file: S goes in behind A, B makes room.
        let d = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("S", Some("A")),
            ("B", Some("S")),
            ("T", None),
        ]);
        assert_eq!(d, Ok(vec![join("S", Some("A"))]));
        // Two at once, one behind the other.
        let d = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("B", Some("A")),
            ("S", Some("B")),
            ("T", Some("S")),
        ]);
        assert_eq!(d, Ok(vec![join("S", Some("B")), join("T", Some("S"))]));
    }

    #[test]
    fn a_follower_dropped_or_parked_leaves_and_the_one_behind_relinks() {
        let parked = diff(&[
            ("Leader", None),
            ("B", Some("Leader")),
            ("A", None),
            ("S", None),
            ("T", None),
        ]);
        assert_eq!(parked, Ok(vec![leave("A")]));
        let dropped = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("S", None),
            ("T", None),
        ]);
        assert_eq!(dropped, Ok(vec![leave("B")]));
    }

    #[test]
    fn what_join_and_leave_cannot_reach_is_refused_naming_the_rover() {
        let e = diff(&[("A", None), ("Leader", Some("A")), ("B", Some("A"))]).unwrap_err();
        assert!(matches!(e, TopologyError::Leader { .. }), "{e}");
        let e = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("B", Some("A")),
            ("New", Some("B")),
        ])
        .unwrap_err();
        assert_eq!(e, TopologyError::NewRover("New".into()));
        // B moved ahead of A: A would still follow the Leader.
        let e = diff(&[("Leader", None), ("B", Some("Leader")), ("A", Some("B"))]).unwrap_err();
        assert!(
            matches!(&e, TopologyError::Unreachable { rover, .. } if rover == "A"),
            "{e}"
        );
        // S beside B behind A.
        let e = diff(&[
            ("Leader", None),
            ("A", Some("Leader")),
            ("B", Some("A")),
            ("S", Some("A")),
        ])
        .unwrap_err();
        assert!(
            matches!(&e, TopologyError::Branch { rover, other, .. } if rover == "S" && other == "B"),
            "{e}"
        );
    }

    #[test]
    fn a_rover_that_left_cannot_come_back_through_the_file() {
        let run = running();
        let mut lineup = Lineup::new(&run);
        let l = lineup.plan_leave("B", |_| false).unwrap();
        lineup.record_leave(l);
        let e = steps(&lineup, &run, &run).unwrap_err();
        assert_eq!(e, TopologyError::Lineup(LineupError::Left("B".into())));
    }
}
