//! One run directory read back: `summary.csv`, `records/<rover>.csv`, and every rover's track
//! (the Leader's comes from the `leader_world_cs_*` columns of a rover that follows it).
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::table::Table;
use super::AnalysisError;
use crate::band::{Band, BandState};
use crate::record::scene::SceneFile;
use crate::record::SummaryRow;
use crate::sim::scene::SCAN_RAYS;

/// One control tick of one follower, as recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    pub time: f64,
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
    pub leader_x: f64,
    pub leader_z: f64,
    /// Absent in records that lack the `leader_compass_heading` column.
    pub leader_heading_deg: Option<f64>,
    pub distance: f64,
    pub state: BandState,
    pub band: Band,
    /// `optimal_follower_distance`, or the band's midpoint where that column is missing.
    pub optimal: f64,
    /// Contacts with other rovers begun this tick (0 where the column is empty or missing).
    pub contacts: u64,
    /// The safety filter's state (`avoid` column); `None` where the column is empty or missing.
    pub avoid: Option<Avoid>,
    /// The least time to collision (`ttc` column), s; `None` when nothing was closing.
    pub ttc_s: Option<f64>,
    /// A slotted follower's slot (`slot_x`, `slot_z`) and its signed distance from it
    /// (`slot_error`); `None` for a follower without a slot.
    pub slot: Option<SlotReading>,
    /// The tick's `scan()` ranges (`scan` column: ray 0 ahead, then every 45 degrees
    /// clockwise); `None` where the column is empty or missing.
    pub scan: Option<[f64; SCAN_RAYS]>,
}

/// What the safety filter did on a tick, as the `avoid` column says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Avoid {
    None,
    Slowing,
    Steering,
    Stopped,
}

impl Avoid {
    fn parse(text: &str) -> Option<Avoid> {
        Some(match text {
            "none" => Avoid::None,
            "slowing" => Avoid::Slowing,
            "steering" => Avoid::Steering,
            "stopped" => Avoid::Stopped,
            _ => return None,
        })
    }

    /// The filter changed the law's command.
    pub fn is_active(self) -> bool {
        self != Avoid::None
    }

    /// 0 none, 1 slowing, 2 steering, 3 stopped: the replay's code.
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// A slotted follower's slot on one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotReading {
    pub x: f64,
    pub z: f64,
    /// Distance from the slot, positive when behind it.
    pub error: f64,
}

impl Tick {
    /// Distance minus the optimal distance: positive is too far.
    pub fn deviation(&self) -> f64 {
        self.distance - self.optimal
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FollowerRecords {
    pub rover: String,
    pub leader: String,
    pub ticks: Vec<Tick>,
}

/// Where a rover was, sample by sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPoint {
    pub time: f64,
    pub x: f64,
    pub z: f64,
    pub heading_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub name: String,
    /// `None` for the Leader.
    pub leader: Option<String>,
    /// Hops from the Leader: 0 for the Leader, 1 for the first follower.
    pub depth: usize,
    pub points: Vec<TrackPoint>,
}

pub fn read_records(path: &Path) -> Result<Vec<Tick>, AnalysisError> {
    let t = Table::read(path)?;
    // A follower that never had a leader pose wrote no row, and so no header either.
    if t.is_empty() {
        return Ok(Vec::new());
    }
    let time = t.column("time")?;
    let x = t.column("follower_world_cs_x")?;
    let z = t.column("follower_world_cs_z")?;
    let heading = t.column("follower_compass_heading")?;
    let lx = t.column("leader_world_cs_x")?;
    let lz = t.column("leader_world_cs_z")?;
    let lh = t.optional_column("leader_compass_heading");
    let distance = t.column("distance")?;
    let too_far = t.column("max_follower_distance")?;
    let too_close = t.column("min_follower_distance")?;
    let state = t.optional_column("band_state");
    let optimal = t.optional_column("optimal_follower_distance");
    let watchdog = t.optional_column("watchdog");
    let contacts = t.optional_column("contacts");
    let avoid = t.optional_column("avoid");
    let ttc = t.optional_column("ttc");
    let scan = t.optional_column("scan");
    let slot = match (
        t.optional_column("slot_x"),
        t.optional_column("slot_z"),
        t.optional_column("slot_error"),
    ) {
        (Some(x), Some(z), Some(e)) => Some((x, z, e)),
        _ => None,
    };
    let mut out = Vec::with_capacity(t.len());
    for r in 0..t.len() {
        // A tick the watchdog stopped was not controlled and has no distance to show: the
        // replay and plots leave it out, as the band tally does.
        if watchdog.is_some_and(|c| !t.text(r, c).is_empty()) {
            continue;
        }
        let band = Band {
            too_close: t.number(r, too_close)?,
            too_far: t.number(r, too_far)?,
        };
        let d = t.number(r, distance)?;
        let state = match state {
            Some(c) => match t.text(r, c) {
                "in_band" => BandState::InBand,
                "too_far" => BandState::TooFar,
                "too_close" => BandState::TooClose,
                _ => return Err(t.bad(r, c, "not one of in_band, too_far, too_close")),
            },
            None => band.classify(d),
        };
        out.push(Tick {
            time: t.number(r, time)?,
            x: t.number(r, x)?,
            z: t.number(r, z)?,
            heading_deg: t.number(r, heading)?,
            leader_x: t.number(r, lx)?,
            leader_z: t.number(r, lz)?,
            leader_heading_deg: lh.map(|c| t.number(r, c)).transpose()?,
            distance: d,
            state,
            optimal: match optimal {
                Some(c) => t.number(r, c)?,
                None => band.optimal(),
            },
            band,
            contacts: match contacts {
                Some(c) if !t.text(r, c).is_empty() => t
                    .text(r, c)
                    .parse()
                    .map_err(|_| t.bad(r, c, "not a count of contacts"))?,
                _ => 0,
            },
            avoid: match avoid {
                Some(c) if !t.text(r, c).is_empty() => {
                    Some(Avoid::parse(t.text(r, c)).ok_or_else(|| {
                        t.bad(r, c, "not one of none, slowing, steering, stopped")
                    })?)
                }
                _ => None,
            },
            // Any time to collision at all, however long: a slow approach far off is one.
            ttc_s: match ttc {
                Some(c) if !t.text(r, c).is_empty() => match t.text(r, c).parse::<f64>() {
                    Ok(v) if v >= 0.0 => Some(v),
                    _ => return Err(t.bad(r, c, "not a time to collision (s, 0 or more)")),
                },
                _ => None,
            },
            // NaN where the slot was not known this tick (no leader path yet).
            slot: match slot {
                Some((x, z, e)) if t.text(r, x) != "NaN" => Some(SlotReading {
                    x: t.number(r, x)?,
                    z: t.number(r, z)?,
                    error: t.number(r, e)?,
                }),
                _ => None,
            },
            scan: match scan {
                Some(c) if !t.text(r, c).is_empty() => Some(
                    parse_scan(t.text(r, c))
                        .ok_or_else(|| t.bad(r, c, "not 8 ranges (0 or more) joined by ';'"))?,
                ),
                _ => None,
            },
        });
    }
    Ok(out)
}

/// A `scan` cell: eight finite ranges, 0 or more, joined by `;`.
fn parse_scan(text: &str) -> Option<[f64; SCAN_RAYS]> {
    let mut out = [0.0; SCAN_RAYS];
    let mut parts = text.split(';');
    for r in out.iter_mut() {
        let v: f64 = parts.next()?.trim().parse().ok()?;
        if !(v.is_finite() && v >= 0.0) {
            return None;
        }
        *r = v;
    }
    parts.next().is_none().then_some(out)
}

/// Hops from the root for every rover named in `pairs` (rover, leader); the root is the one
/// leader that is not itself a follower. Errors on a cycle or several roots.
pub fn depths(
    pairs: &[(String, String)],
    path: &Path,
) -> Result<(String, BTreeMap<String, usize>), AnalysisError> {
    let parent: BTreeMap<&str, &str> = pairs
        .iter()
        .map(|(r, l)| (r.as_str(), l.as_str()))
        .collect();
    let invalid = |message: String| AnalysisError::Invalid {
        path: path.to_path_buf(),
        message,
    };
    let mut roots: Vec<&str> = pairs
        .iter()
        .map(|(_, l)| l.as_str())
        .filter(|l| !parent.contains_key(l))
        .collect();
    roots.sort_unstable();
    roots.dedup();
    let root = match roots[..] {
        [one] => one.to_string(),
        [] => return Err(invalid("the followers form a cycle: no leader".into())),
        _ => return Err(invalid(format!("more than one leader: {roots:?}"))),
    };
    let mut out = BTreeMap::new();
    for (rover, _) in pairs {
        let mut depth = 0;
        let mut cur = rover.as_str();
        while let Some(p) = parent.get(cur) {
            depth += 1;
            if depth > pairs.len() {
                return Err(invalid(format!("{rover} is on a cycle of followers")));
            }
            cur = p;
        }
        out.insert(rover.clone(), depth);
    }
    Ok((root, out))
}

/// A whole run directory.
#[derive(Debug, Clone)]
pub struct RunData {
    pub dir: PathBuf,
    pub summary: Vec<SummaryRow>,
    /// In the summary's order (the topology's).
    pub followers: Vec<FollowerRecords>,
    pub leader: String,
    pub depth: BTreeMap<String, usize>,
    /// `scene.json`: the rocks, terrain and intruders; `None` for a run without them.
    pub scene: Option<SceneFile>,
}

impl RunData {
    /// Reads `DIR/summary.csv` and `DIR/records/<rover>.csv` for every follower it names.
    pub fn load(dir: &Path) -> Result<RunData, AnalysisError> {
        let summary_path = dir.join("summary.csv");
        let summary = crate::record::read_summary(&summary_path)?;
        let pairs: Vec<(String, String)> = summary
            .iter()
            .map(|s| (s.rover.clone(), s.leader.clone()))
            .collect();
        let (leader, depth) = depths(&pairs, &summary_path)?;
        let mut followers = Vec::with_capacity(summary.len());
        for s in &summary {
            let path = dir.join("records").join(format!("{}.csv", s.rover));
            followers.push(FollowerRecords {
                rover: s.rover.clone(),
                leader: s.leader.clone(),
                ticks: read_records(&path)?,
            });
        }
        let scene = SceneFile::read(dir).map_err(|e| AnalysisError::Invalid {
            path: dir.join(crate::record::scene::FILE),
            message: e.to_string(),
        })?;
        Ok(RunData {
            dir: dir.to_path_buf(),
            summary,
            followers,
            leader,
            depth,
            scene,
        })
    }

    /// Simulated seconds from the first to the last tick of any follower.
    pub fn duration_s(&self) -> f64 {
        self.followers
            .iter()
            .filter_map(|f| f.ticks.last())
            .map(|t| t.time)
            .fold(0.0, f64::max)
    }

    /// Every rover's track, the Leader first, then the followers in the summary's order.
    pub fn tracks(&self) -> Vec<Track> {
        let mut out = Vec::with_capacity(self.followers.len() + 1);
        let first = self
            .followers
            .iter()
            .find(|f| f.leader == self.leader && !f.ticks.is_empty());
        let mut leader_points: Vec<TrackPoint> = first
            .map(|f| {
                f.ticks
                    .iter()
                    .map(|t| TrackPoint {
                        time: t.time,
                        x: t.leader_x,
                        z: t.leader_z,
                        heading_deg: t.leader_heading_deg.unwrap_or(f64::NAN),
                    })
                    .collect()
            })
            .unwrap_or_default();
        fill_heading_from_motion(&mut leader_points);
        out.push(Track {
            name: self.leader.clone(),
            leader: None,
            depth: 0,
            points: leader_points,
        });
        for f in &self.followers {
            out.push(Track {
                name: f.rover.clone(),
                leader: Some(f.leader.clone()),
                depth: self.depth.get(&f.rover).copied().unwrap_or(1),
                points: f
                    .ticks
                    .iter()
                    .map(|t| TrackPoint {
                        time: t.time,
                        x: t.x,
                        z: t.z,
                        heading_deg: t.heading_deg,
                    })
                    .collect(),
            });
        }
        out
    }
}

/// Replaces missing headings (NaN) with the direction of motion, carried over while standing still.
fn fill_heading_from_motion(points: &mut [TrackPoint]) {
    let mut last = 0.0;
    for i in 0..points.len() {
        if points[i].heading_deg.is_finite() {
            last = points[i].heading_deg;
            continue;
        }
        let next = points[i + 1..]
            .iter()
            .find(|p| (p.x, p.z) != (points[i].x, points[i].z));
        if let Some(n) = next {
            last = (n.x - points[i].x)
                .atan2(n.z - points[i].z)
                .to_degrees()
                .rem_euclid(360.0);
        }
        points[i].heading_deg = last;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(p: &[(&str, &str)]) -> Vec<(String, String)> {
        p.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    #[test]
    fn depth_is_hops_from_the_leader() {
        let (root, d) = depths(
            &pairs(&[
                ("Rover", "Leader"),
                ("F2", "Rover"),
                ("F3", "F2"),
                ("S", "Rover"),
            ]),
            Path::new("s.csv"),
        )
        .unwrap();
        assert_eq!(root, "Leader");
        assert_eq!((d["Rover"], d["F2"], d["F3"], d["S"]), (1, 2, 3, 2));
    }

    #[test]
    fn cycles_and_two_leaders_are_errors() {
        let p = Path::new("s.csv");
        assert!(depths(&pairs(&[("A", "B"), ("B", "A")]), p).is_err());
        let e = depths(&pairs(&[("A", "X"), ("B", "Y")]), p).unwrap_err();
        assert!(e.to_string().contains("more than one leader"), "{e}");
    }

    #[test]
    fn leader_heading_follows_its_motion_when_not_recorded() {
        let p = |t, x, z| TrackPoint {
            time: t,
            x,
            z,
            heading_deg: f64::NAN,
        };
        let mut pts = vec![p(0.0, 0.0, 0.0), p(1.0, 1.0, 0.0), p(2.0, 1.0, 1.0)];
        fill_heading_from_motion(&mut pts);
        let h: Vec<f64> = pts.iter().map(|p| p.heading_deg.round()).collect();
        assert_eq!(h, vec![90.0, 0.0, 0.0]);
    }

    #[test]
    fn records_with_extra_and_reordered_columns_load() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("records")).unwrap();
        std::fs::write(
            dir.path().join("summary.csv"),
            "leader,rover,new_column,in_band_pct,too_far_pct,too_close_pct,ticks,min_distance\n\
             Leader,Rover,x,50,50,0,2,13\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("records/Rover.csv"),
            "distance,time,extra,follower_world_cs_z,follower_world_cs_x,follower_compass_heading,\
             leader_world_cs_x,leader_world_cs_z,max_follower_distance,min_follower_distance,\
             optimal_follower_distance,band_state\n\
             13,0,a,1,2,0,2,14,15,12,13.5,in_band\n\
             16,0.1,b,1.5,2,0,2,17.5,15,12,13.5,too_far\n",
        )
        .unwrap();
        let run = RunData::load(dir.path()).unwrap();
        assert_eq!(run.leader, "Leader");
        let ticks = &run.followers[0].ticks;
        assert_eq!(
            (ticks[1].x, ticks[1].z, ticks[1].state),
            (2.0, 1.5, BandState::TooFar)
        );
        assert_eq!(ticks[0].deviation(), -0.5);
        let tracks = run.tracks();
        assert_eq!(tracks[0].name, "Leader");
        // No leader heading column: the Leader's heading is its direction of motion (north).
        assert_eq!(tracks[0].points[0].heading_deg, 0.0);
        assert_eq!(run.duration_s(), 0.1);
    }

    #[test]
    fn scan_cells_are_eight_ranges_or_an_error() {
        assert_eq!(
            parse_scan("10;10;3.5;10;10;10;10;0"),
            Some([10.0, 10.0, 3.5, 10.0, 10.0, 10.0, 10.0, 0.0])
        );
        for bad in [
            "1;2;3",
            "1;2;3;4;5;6;7;8;9",
            "1;2;3;4;5;6;7;x",
            "1;2;3;4;5;6;7;-1",
            "NaN;1;1;1;1;1;1;1",
        ] {
            assert_eq!(parse_scan(bad), None, "{bad}");
        }
    }
}
