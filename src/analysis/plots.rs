//! Static SVG plots of a run, for a person without a browser: `paths.svg` (every path, start
//! and end marked) and `deviation.svg` (distance minus optimal over time per follower, band shaded).
use std::path::PathBuf;

use plotters::prelude::*;

use super::run::RunData;
use super::{write_file, AnalysisError};

/// The replay page's colours: the Leader dark, then one colour per follower.
const LEADER_COLOUR: RGBColor = RGBColor(0x26, 0x32, 0x38);
const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x17, 0xbe, 0xcf),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0xbc, 0xbd, 0x22),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
];
const BAND_FILL: RGBColor = RGBColor(0x2b, 0x93, 0x48);

/// Colour of the `i`-th rover (0 = the Leader), as on the replay page.
pub fn colour(i: usize) -> RGBColor {
    if i == 0 {
        LEADER_COLOUR
    } else {
        PALETTE[(i - 1) % PALETTE.len()]
    }
}

fn plot_err(path: &std::path::Path) -> impl Fn(String) -> AnalysisError + '_ {
    move |message| AnalysisError::Plot {
        path: path.to_path_buf(),
        message,
    }
}

/// `paths.svg` as text.
pub fn paths_svg(run: &RunData) -> Result<String, String> {
    let tracks = run.tracks();
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in tracks.iter().flat_map(|t| t.points.iter()) {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        z0 = z0.min(p.z);
        z1 = z1.max(p.z);
    }
    if x0 > x1 {
        return Err("no positions recorded".into());
    }
    // Equal scale on both axes: widen the narrower range to the plot area's aspect.
    let (w, h) = (1000u32, 820u32);
    let (area_w, area_h) = (f64::from(w) - 90.0, f64::from(h) - 110.0);
    let pad = 5.0;
    let (mut dx, mut dz) = (x1 - x0 + 2.0 * pad, z1 - z0 + 2.0 * pad);
    if dx / dz < area_w / area_h {
        dx = dz * area_w / area_h;
    } else {
        dz = dx * area_h / area_w;
    }
    let (cx, cz) = ((x0 + x1) / 2.0, (z0 + z1) / 2.0);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "Paths, {:.0} s simulated (circle: start, cross: end)",
                    run.duration_s()
                ),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(cx - dx / 2.0..cx + dx / 2.0, cz - dz / 2.0..cz + dz / 2.0)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("x (east, units)")
            .y_desc("z (north, units)")
            .light_line_style(RGBColor(0xee, 0xee, 0xee))
            .draw()
            .map_err(e)?;
        for (i, track) in tracks.iter().enumerate() {
            let c = colour(i);
            let style = ShapeStyle::from(&c).stroke_width(2);
            chart
                .draw_series(LineSeries::new(
                    track.points.iter().map(|p| (p.x, p.z)),
                    style,
                ))
                .map_err(e)?
                .label(match &track.leader {
                    None => format!("{} (leader)", track.name),
                    Some(l) => format!("{} follows {l}", track.name),
                })
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], style));
            if let (Some(first), Some(last)) = (track.points.first(), track.points.last()) {
                chart
                    .draw_series([Circle::new((first.x, first.z), 6, c.filled())])
                    .map_err(e)?;
                chart
                    .draw_series([Cross::new((last.x, last.z), 7, c.stroke_width(3))])
                    .map_err(e)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    Ok(svg)
}

/// `deviation.svg` as text: one panel per follower, sharing the time and deviation axes.
pub fn deviation_svg(run: &RunData) -> Result<String, String> {
    let followers: Vec<_> = run
        .followers
        .iter()
        .filter(|f| !f.ticks.is_empty())
        .collect();
    if followers.is_empty() {
        return Err("no follower has a recorded tick".into());
    }
    let duration = run.duration_s().max(1e-3);
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for t in followers.iter().flat_map(|f| f.ticks.iter()) {
        lo = lo.min(t.deviation()).min(t.band.too_close - t.optimal);
        hi = hi.max(t.deviation()).max(t.band.too_far - t.optimal);
    }
    let margin = 0.08 * (hi - lo).max(1e-3);
    let (lo, hi) = (lo - margin, hi + margin);
    let panel_h = 200u32;
    let (w, h) = (1000u32, 40 + panel_h * followers.len() as u32);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let root = root
            .titled(
                "Deviation from the optimal distance (distance - optimal); the band is shaded",
                ("sans-serif", 20),
            )
            .map_err(e)?;
        let panels = root.split_evenly((followers.len(), 1));
        for (f, panel) in followers.iter().zip(panels.iter()) {
            let i = run
                .followers
                .iter()
                .position(|g| g.rover == f.rover)
                .map_or(1, |p| p + 1);
            let band = f.ticks[0].band;
            let optimal = f.ticks[0].optimal;
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!(
                        "{} follows {} (band {}..{}, optimal {})",
                        f.rover, f.leader, band.too_close, band.too_far, optimal
                    ),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(0.0..duration, lo..hi)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("simulated time (s)")
                .y_desc("units")
                .light_line_style(RGBColor(0xf0, 0xf0, 0xf0))
                .draw()
                .map_err(e)?;
            chart
                .draw_series([Rectangle::new(
                    [
                        (0.0, band.too_close - optimal),
                        (duration, band.too_far - optimal),
                    ],
                    BAND_FILL.mix(0.18).filled(),
                )])
                .map_err(e)?;
            chart
                .draw_series(LineSeries::new(
                    [(0.0, 0.0), (duration, 0.0)],
                    BLACK.mix(0.3),
                ))
                .map_err(e)?;
            chart
                .draw_series(LineSeries::new(
                    f.ticks.iter().map(|t| (t.time, t.deviation())),
                    colour(i).stroke_width(2),
                ))
                .map_err(e)?;
        }
        root.present().map_err(e)?;
    }
    Ok(svg)
}

/// Writes `DIR/paths.svg` and `DIR/deviation.svg`; returns their paths.
pub fn write(run: &RunData) -> Result<Vec<PathBuf>, AnalysisError> {
    let paths = run.dir.join("paths.svg");
    let svg = paths_svg(run).map_err(plot_err(&paths))?;
    write_file(&paths, svg.as_bytes())?;
    let deviation = run.dir.join("deviation.svg");
    let svg = deviation_svg(run).map_err(plot_err(&deviation))?;
    write_file(&deviation, svg.as_bytes())?;
    Ok(vec![paths, deviation])
}
