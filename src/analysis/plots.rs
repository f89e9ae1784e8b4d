//! Static SVG plots of a run, for a person without a browser: `paths.svg` (every path, start
//! and end marked) and `deviation.svg` (distance minus optimal over time per follower, band shaded).
use std::path::PathBuf;

use plotters::coord::types::RangedCoordf64;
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

/// Size of `paths.svg`, px.
const PATHS_SIZE: (u32, u32) = (1000, 820);
/// Room around the outermost positions, units.
const PATHS_PAD: f64 = 5.0;

/// The x and z ranges that hold `extent` (`[x0, x1, z0, z1]`) with `pad` around it, centred
/// on it, and have the aspect of a plot area of `area` px, so that a unit is as long
/// across as it is up (the narrower range is widened).
pub fn equal_aspect(
    extent: [f64; 4],
    pad: f64,
    area: (u32, u32),
) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let [x0, x1, z0, z1] = extent;
    let (area_w, area_h) = (f64::from(area.0.max(1)), f64::from(area.1.max(1)));
    let (mut dx, mut dz) = (x1 - x0 + 2.0 * pad, z1 - z0 + 2.0 * pad);
    if dx / dz < area_w / area_h {
        dx = dz * area_w / area_h;
    } else {
        dz = dx * area_h / area_w;
    }
    let (cx, cz) = ((x0 + x1) / 2.0, (z0 + z1) / 2.0);
    (cx - dx / 2.0..cx + dx / 2.0, cz - dz / 2.0..cz + dz / 2.0)
}

/// `paths.svg`'s chart on `root` over the given ranges (caption and label areas included).
fn paths_chart<'a, DB: DrawingBackend + 'a>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    caption: &str,
    x: std::ops::Range<f64>,
    z: std::ops::Range<f64>,
) -> Result<ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>, String> {
    ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, z)
        .map_err(|e| e.to_string())
}

/// `paths.svg` as text.
pub fn paths_svg(run: &RunData) -> Result<String, String> {
    let tracks = run.tracks();
    let (mut x0, mut x1, mut z0, mut z1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in tracks.iter().flat_map(|t| t.points.iter()) {
        if p.x.is_finite() && p.z.is_finite() {
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            z0 = z0.min(p.z);
            z1 = z1.max(p.z);
        }
    }
    if x0 > x1 {
        return Err("no positions recorded".into());
    }
    let (w, h) = PATHS_SIZE;
    let caption = format!(
        "Paths, {:.0} s simulated (circle: start, cross: end)",
        run.duration_s()
    );
    // The plot area is what is left after the caption and the label areas: measured on a
    // scratch chart of the same size, so the aspect is exact.
    let area = {
        let mut scratch = String::new();
        let root = SVGBackend::with_string(&mut scratch, (w, h)).into_drawing_area();
        let chart = paths_chart(&root, &caption, 0.0..1.0, 0.0..1.0)?;
        chart.plotting_area().dim_in_pixel()
    };
    let (xs, zs) = equal_aspect([x0, x1, z0, z1], PATHS_PAD, area);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (w, h)).into_drawing_area();
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = paths_chart(&root, &caption, xs, zs)?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_aspect_fits_the_data_and_keeps_units_square() {
        // A pair 14 units apart on z, not moving on x: 24 x 10 units with the padding,
        // widened on x to a 900 x 700 px area.
        let (x, z) = equal_aspect([1.0, 1.0, 0.9, 14.9], 5.0, (900, 700));
        assert!(
            (z.start - -4.1).abs() < 1e-9 && (z.end - 19.9).abs() < 1e-9,
            "{z:?}"
        );
        let px_per_unit_x = 900.0 / (x.end - x.start);
        let px_per_unit_z = 700.0 / (z.end - z.start);
        assert!((px_per_unit_x - px_per_unit_z).abs() < 1e-9);
        assert!(((x.start + x.end) / 2.0 - 1.0).abs() < 1e-9, "{x:?}");
        // Wide data is widened on z instead.
        let (x, z) = equal_aspect([0.0, 200.0, 0.0, 10.0], 5.0, (900, 700));
        assert!((x.end - x.start - 210.0).abs() < 1e-9, "{x:?}");
        assert!(
            ((z.end - z.start) - 210.0 * 700.0 / 900.0).abs() < 1e-9,
            "{z:?}"
        );
    }
}
