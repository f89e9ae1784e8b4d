//! `replay.html`: one self-contained page (no network: data, script and style inline) that
//! replays a run in any browser. The page itself is `replay.html` next to this file.
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::run::RunData;
use super::{write_file, AnalysisError};
use crate::band::BandState;
use crate::record::scene::SceneFile;
use crate::record::SummaryRow;
use crate::sim::scene::SCAN_RAYS;

const TEMPLATE: &str = include_str!("replay.html");
const DATA_SLOT: &str = "/*REPLAY_DATA*/";
/// Longer tracks are thinned to this many samples so the page stays a few megabytes.
const MAX_POINTS: usize = 12_000;

#[derive(Debug, Serialize)]
struct PageData<'a> {
    title: String,
    note: String,
    duration_s: f64,
    rovers: Vec<RoverData>,
    summary: &'a [SummaryRow],
    /// Rocks, terrain and intruders (`scene.json`); absent for a run without them.
    #[serde(skip_serializing_if = "Option::is_none")]
    scene: Option<&'a SceneFile>,
}

#[derive(Debug, Serialize)]
struct BandData {
    too_close: f64,
    too_far: f64,
    optimal: f64,
}

#[derive(Debug, Serialize)]
struct RoverData {
    name: String,
    leader: Option<String>,
    depth: usize,
    t: Vec<f64>,
    x: Vec<f64>,
    z: Vec<f64>,
    h: Vec<f64>,
    /// Followers only: 0 in band, 1 too far, 2 too close, per sample.
    #[serde(skip_serializing_if = "Option::is_none")]
    state: Option<Vec<u8>>,
    /// Followers only: distance minus the optimal distance, per sample.
    #[serde(skip_serializing_if = "Option::is_none")]
    dev: Option<Vec<f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    band: Option<BandData>,
    /// Followers only: (time, x, z) of every tick in which it began a contact with
    /// another rover, from every tick (never thinned).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    contacts: Vec<(f64, f64, f64)>,
    /// Followers only, where the records say: the safety filter's state per sample (0 none,
    /// 1 slowing, 2 steering, 3 stopped).
    #[serde(skip_serializing_if = "Option::is_none")]
    avoid: Option<Vec<u8>>,
    /// Slotted followers only: where the slot was, per sample (`null` where not known).
    #[serde(skip_serializing_if = "Option::is_none")]
    slot_x: Option<Vec<Option<f64>>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    slot_z: Option<Vec<Option<f64>>>,
    /// Followers that scanned (`[safety] scan`): the eight ranges per sample, from the
    /// rover's GPS point at its heading + 45 k degrees (`null` where it has no reading).
    #[serde(skip_serializing_if = "Option::is_none")]
    scan: Option<Vec<Option<[f64; SCAN_RAYS]>>>,
}

/// Millimetre precision is plenty on screen and keeps the page small.
fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn state_code(s: BandState) -> u8 {
    match s {
        BandState::InBand => 0,
        BandState::TooFar => 1,
        BandState::TooClose => 2,
    }
}

/// The page for a run, as a string.
pub fn render(run: &RunData) -> Result<String, AnalysisError> {
    let tracks = run.tracks();
    let longest = tracks.iter().map(|t| t.points.len()).max().unwrap_or(0);
    let stride = longest.div_ceil(MAX_POINTS).max(1);
    let mut rovers = Vec::with_capacity(tracks.len());
    for track in &tracks {
        let keep = |i: usize| i.is_multiple_of(stride) || i + 1 == track.points.len();
        let pts: Vec<_> = track
            .points
            .iter()
            .enumerate()
            .filter(|(i, _)| keep(*i))
            .map(|(_, p)| *p)
            .collect();
        let follower = track
            .leader
            .as_ref()
            .and_then(|_| run.followers.iter().find(|f| f.rover == track.name));
        let mut avoid = None;
        let (mut slot_x, mut slot_z) = (None, None);
        let mut scan = None;
        let (state, dev, band) = match follower {
            Some(f) => {
                let ticks: Vec<_> = f
                    .ticks
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| keep(*i))
                    .map(|(_, t)| *t)
                    .collect();
                if ticks.iter().any(|t| t.avoid.is_some()) {
                    avoid = Some(
                        ticks
                            .iter()
                            .map(|t| t.avoid.map_or(0, |a| a.code()))
                            .collect(),
                    );
                }
                if ticks.iter().any(|t| t.slot.is_some()) {
                    slot_x = Some(ticks.iter().map(|t| t.slot.map(|s| mm(s.x))).collect());
                    slot_z = Some(ticks.iter().map(|t| t.slot.map(|s| mm(s.z))).collect());
                }
                if ticks.iter().any(|t| t.scan.is_some()) {
                    scan = Some(ticks.iter().map(|t| t.scan.map(|r| r.map(mm))).collect());
                }
                let band = ticks.first().map(|t| BandData {
                    too_close: t.band.too_close,
                    too_far: t.band.too_far,
                    optimal: t.optimal,
                });
                (
                    Some(ticks.iter().map(|t| state_code(t.state)).collect()),
                    Some(ticks.iter().map(|t| mm(t.deviation())).collect()),
                    band,
                )
            }
            None => (None, None, None),
        };
        let contacts = follower
            .map(|f| {
                f.ticks
                    .iter()
                    .filter(|t| t.contacts > 0)
                    .map(|t| (mm(t.time), mm(t.x), mm(t.z)))
                    .collect()
            })
            .unwrap_or_default();
        if follower.is_some() && band.is_none() {
            // A follower without a single tick has nothing to show; the summary still lists it.
            continue;
        }
        rovers.push(RoverData {
            name: track.name.clone(),
            leader: track.leader.clone(),
            depth: track.depth,
            t: pts.iter().map(|p| mm(p.time)).collect(),
            x: pts.iter().map(|p| mm(p.x)).collect(),
            z: pts.iter().map(|p| mm(p.z)).collect(),
            h: pts
                .iter()
                .map(|p| (p.heading_deg * 100.0).round() / 100.0)
                .collect(),
            state,
            dev,
            band,
            contacts,
            avoid,
            slot_x,
            slot_z,
            scan,
        });
    }
    if rovers.len() < 2 {
        return Err(AnalysisError::Invalid {
            path: run.dir.join("records"),
            message: "no follower has a single recorded tick: nothing to replay".into(),
        });
    }
    let name = run
        .dir
        .canonicalize()
        .ok()
        .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_else(|| run.dir.display().to_string());
    let mut note = format!(
        "{} rovers, {:.1} s simulated, from {}.",
        rovers.len(),
        run.duration_s(),
        run.dir.display()
    );
    if stride > 1 {
        note.push_str(&format!(" Every {stride}th tick is shown."));
    }
    let page = PageData {
        title: format!("convoy replay: {name}"),
        note,
        duration_s: run.duration_s(),
        rovers,
        summary: &run.summary,
        scene: run.scene.as_ref(),
    };
    let json = serde_json::to_string(&page).map_err(|e| AnalysisError::Invalid {
        path: run.dir.clone(),
        message: format!("cannot encode the replay data: {e}"),
    })?;
    Ok(TEMPLATE.replacen(DATA_SLOT, &script_safe(&json), 1))
}

/// JSON that cannot end its `<script>` element early: `<`, `>` and `&` only occur inside
/// JSON strings, where their `\u` escapes mean the same.
fn script_safe(json: &str) -> String {
    json.replace('<', "\\u003c")
        .replace('>', "\\u003e")
        .replace('&', "\\u0026")
}

/// Writes `DIR/replay.html` and returns its path.
pub fn write(run: &RunData) -> Result<PathBuf, AnalysisError> {
    let path = run.dir.join("replay.html");
    write_file(&path, render(run)?.as_bytes())?;
    Ok(path)
}

/// Reads a run directory and writes its replay.
pub fn write_for(dir: &Path) -> Result<PathBuf, AnalysisError> {
    write(&RunData::load(dir)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_safe_json_still_parses_to_the_same_text() {
        let v = serde_json::json!({"name": "</script><b>&amp;"});
        let safe = script_safe(&v.to_string());
        assert!(!safe.contains("</script>") && !safe.contains('<') && !safe.contains('&'));
        let back: serde_json::Value = serde_json::from_str(&safe).unwrap();
        assert_eq!(back, v);
    }

    #[test]
    fn template_has_one_data_slot_and_no_external_resources() {
        assert_eq!(TEMPLATE.matches(DATA_SLOT).count(), 1);
        for banned in ["src=", "href=", "http:", "https:", "@import", "url("] {
            assert!(
                !TEMPLATE.contains(banned),
                "the page must stay self-contained: {banned}"
            );
        }
    }
}
