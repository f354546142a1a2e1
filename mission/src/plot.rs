//! `trajectory.png`, in the style of the paper's Figures 4-6: vehicle track
//! in red, detections as blue crosses, the OpArea in green, the declared
//! source as a black dot; plus the true source and a faint snapshot of the
//! plume's filaments.

use std::path::Path;
use std::sync::OnceLock;

use cpt_protocol::config::OpArea;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use cpt_planner::V2;

use crate::outcome::MissionRun;

/// Fonts looked for, in order; without one the chart is drawn unlabelled.
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Register a sans-serif font once; false when none was found.
pub fn fonts_available() -> bool {
    static FOUND: OnceLock<bool> = OnceLock::new();
    *FOUND.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// The chart both figures draw on.
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// What both figures show over their background: the OpArea (line width
/// `area_width`), the track (`track` style), the detections (crosses of
/// `cross` px), the true source and the declared one.
fn overlay(
    chart: &mut Chart<'_, '_>,
    run: &MissionRun,
    area: &OpArea,
    area_width: u32,
    track: ShapeStyle,
    cross: i32,
) -> Result<(), String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let corners = [
        (area.x_min_m, area.y_min_m),
        (area.x_max_m, area.y_min_m),
        (area.x_max_m, area.y_max_m),
        (area.x_min_m, area.y_max_m),
        (area.x_min_m, area.y_min_m),
    ];
    chart
        .draw_series(LineSeries::new(corners, GREEN.stroke_width(area_width)))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(
            run.track.iter().map(|p| (p.x_m, p.y_m)),
            track,
        ))
        .map_err(|x| e(&x))?;
    chart
        .draw_series(
            run.detections
                .iter()
                .map(|d| Cross::new((d.x, d.y), cross, BLUE.stroke_width(1))),
        )
        .map_err(|x| e(&x))?;
    let truth: &[V2] = if run.sources.is_empty() {
        std::slice::from_ref(&run.source)
    } else {
        &run.sources
    };
    chart
        .draw_series(
            truth
                .iter()
                .map(|s| TriangleMarker::new((s.x, s.y), 9, MAGENTA.filled())),
        )
        .map_err(|x| e(&x))?;
    // Every declaration, numbered in the order declared when there are
    // several (a run read back without its list has its one).
    let declared: Vec<V2> = if run.declarations.is_empty() {
        run.declared.into_iter().collect()
    } else {
        run.declarations.iter().map(|d| d.at).collect()
    };
    chart
        .draw_series(
            declared
                .iter()
                .map(|d| Circle::new((d.x, d.y), 7, BLACK.filled())),
        )
        .map_err(|x| e(&x))?;
    if declared.len() > 1 && fonts_available() {
        chart
            .draw_series(declared.iter().enumerate().map(|(i, d)| {
                Text::new(
                    format!("{}", i + 1),
                    (d.x + 4.0, d.y + 4.0),
                    ("sans-serif", 16).into_font().color(&BLACK),
                )
            }))
            .map_err(|x| e(&x))?;
    }
    Ok(())
}

#[derive(Debug, thiserror::Error)]
#[error("{path}: cannot draw the chart: {why}")]
pub struct PlotError {
    pub path: String,
    pub why: String,
}

/// Draw the trajectory chart of a recorded mission.
pub fn trajectory(
    run: &MissionRun,
    area: &OpArea,
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    // The view: the OpArea with a margin, grown to hold the whole track.
    let margin = 40.0;
    let (mut x0, mut x1, mut y0, mut y1) = (
        area.x_min_m - margin,
        area.x_max_m + margin,
        area.y_min_m - margin,
        area.y_max_m + margin,
    );
    for p in &run.track {
        x0 = x0.min(p.x_m - 5.0);
        x1 = x1.max(p.x_m + 5.0);
        y0 = y0.min(p.y_m - 5.0);
        y1 = y1.max(p.y_m + 5.0);
    }
    let legend = "red: track   blue x: detections   green: OpArea   black dots: declared sources (numbered in order)   magenta: true sources   faint: plume filaments at the end";
    let frame = Frame {
        view: (x0..x1, y0..y1),
        title,
        grid: true,
        legend,
        legend_px: 16,
    };
    figure(path, frame, |chart| {
        let e = |x: &dyn std::fmt::Display| x.to_string();
        let plume = RGBAColor(90, 90, 220, 0.18);
        chart
            .draw_series(
                run.plume_snapshot
                    .iter()
                    .filter(|(x, y)| *x >= x0 && *x <= x1 && *y >= y0 && *y <= y1)
                    .map(|&(x, y)| Circle::new((x, y), 2, plume.filled())),
            )
            .map_err(|x| e(&x))?;
        overlay(chart, run, area, 3, RED.stroke_width(2), 4)
    })
}

/// What a figure is made of besides its content.
struct Frame<'a> {
    view: (std::ops::Range<f64>, std::ops::Range<f64>),
    title: &'a str,
    /// Light grid lines (else only the axes).
    grid: bool,
    legend: &'a str,
    legend_px: u32,
}

/// A 1400 px wide PNG at `path` with the frame's view, caption, axes and
/// legend (labels only when a font was found); `draw` adds the content.
fn figure(
    path: &Path,
    frame: Frame<'_>,
    draw: impl FnOnce(&mut Chart<'_, '_>) -> Result<(), String>,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        why: e.to_string(),
    };
    let labels = fonts_available();
    let (xs, ys) = frame.view;
    let width = 1400u32;
    let plot_h =
        (f64::from(width) * (ys.end - ys.start) / (xs.end - xs.start)).clamp(300.0, 1400.0) as u32;
    let root = BitMapBackend::new(path, (width, plot_h + 110)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    // The chart above, the legend's line below it: the x axis' label is
    // the chart area's bottom and must not meet the legend.
    let (chart_area, _legend_area) = root.split_vertically(plot_h + 80);
    let mut builder = ChartBuilder::on(&chart_area);
    builder.margin(15);
    if labels {
        builder
            .caption(frame.title, ("sans-serif", 22))
            .x_label_area_size(40)
            .y_label_area_size(55);
    }
    let mut chart = builder.build_cartesian_2d(xs, ys).map_err(|e| err(&e))?;
    if labels {
        let mut mesh = chart.configure_mesh();
        mesh.x_desc("x east (m)").y_desc("y north (m)");
        if frame.grid {
            mesh.light_line_style(RGBColor(235, 235, 235));
        } else {
            mesh.disable_mesh();
        }
        mesh.draw().map_err(|e| err(&e))?;
    }
    draw(&mut chart).map_err(|e| err(&e))?;
    if labels {
        root.draw(&Text::new(
            frame.legend,
            (20, (plot_h + 85) as i32),
            ("sans-serif", frame.legend_px).into_font().color(&BLACK),
        ))
        .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Colour of a cell of relative posterior `r` (1 at the peak): white to
/// orange to dark red on a log scale over 12 nats.
fn heat(r: f64) -> RGBColor {
    let x = (1.0 + r.max(1e-300).ln() / 12.0).clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64, t: f64| (a + (b - a) * t) as u8;
    if x < 0.5 {
        let t = x / 0.5;
        RGBColor(255, lerp(255.0, 170.0, t), lerp(255.0, 60.0, t))
    } else {
        let t = (x - 0.5) / 0.5;
        RGBColor(
            lerp(255.0, 140.0, t),
            lerp(170.0, 0.0, t),
            lerp(60.0, 0.0, t),
        )
    }
}

/// The source-likelihood figures of a mission: `likelihood.png` the map
/// each first declaration was made from (at the end when none was made),
/// `likelihood-2.png`, ... for the further declarations. `first` is the
/// path of `likelihood.png`; returns the paths written.
pub fn likelihoods(
    run: &MissionRun,
    area: &OpArea,
    title: &str,
    first: &Path,
) -> Result<Vec<std::path::PathBuf>, PlotError> {
    let mut maps: Vec<(String, &cpt_planner::map::MapSnapshot)> = Vec::new();
    if run.declaration_maps.is_empty() {
        maps.extend(
            run.map_snapshot
                .iter()
                .map(|m| (format!("{title}: source likelihood"), m)),
        );
    }
    let several = run.declaration_maps.len() > 1;
    for (i, m) in run.declaration_maps.iter().enumerate() {
        let at = if several {
            format!(" at declaration #{}", i + 1)
        } else {
            " at the declaration".to_string()
        };
        maps.push((format!("{title}: source likelihood{at}"), m));
    }
    let mut written = Vec::new();
    for (i, (title, map)) in maps.into_iter().enumerate() {
        let path = if i == 0 {
            first.to_path_buf()
        } else {
            let stem = first
                .file_stem()
                .map_or("likelihood".into(), |s| s.to_string_lossy());
            first.with_file_name(format!("{stem}-{}.png", i + 1))
        };
        likelihood(run, map, area, &title, &path)?;
        written.push(path);
    }
    Ok(written)
}

/// `likelihood.png`: the source-likelihood map (posterior on a log scale),
/// its 95 % region outlined, the track, the detections, the true and the
/// declared source.
pub fn likelihood(
    run: &MissionRun,
    map: &cpt_planner::map::MapSnapshot,
    area: &OpArea,
    title: &str,
    path: &Path,
) -> Result<(), PlotError> {
    let (x0, y0) = (map.origin.x, map.origin.y);
    let (x1, y1) = (
        x0 + map.nx as f64 * map.cell_m,
        y0 + map.ny as f64 * map.cell_m,
    );
    let legend = format!(
        "posterior (log scale, white to dark red)   green cells: 95 % region{}   grey: track   blue x: detections   black: declared   magenta: true sources",
        map.estimate
            .map_or(String::new(), |e| format!(" ({:.0} m2)", e.region_m2))
    );
    let frame = Frame {
        view: (x0..x1, y0..y1),
        title,
        grid: false,
        legend: &legend,
        legend_px: 15,
    };
    figure(path, frame, |chart| {
        let err = |x: &dyn std::fmt::Display| x.to_string();
        let c = map.cell_m;
        chart
            .draw_series((0..map.ny).flat_map(|j| {
                (0..map.nx).map(move |i| {
                    let (cx, cy) = (x0 + i as f64 * c, y0 + j as f64 * c);
                    Rectangle::new(
                        [(cx, cy), (cx + c, cy + c)],
                        heat(map.relative[j * map.nx + i]).filled(),
                    )
                })
            }))
            .map_err(|e| err(&e))?;
        // The region: cells on its edge.
        let inside = |i: isize, j: isize| {
            i >= 0
                && j >= 0
                && (i as usize) < map.nx
                && (j as usize) < map.ny
                && map.in_region[j as usize * map.nx + i as usize]
        };
        chart
            .draw_series((0..map.ny as isize).flat_map(|j| {
                (0..map.nx as isize).filter_map(move |i| {
                    let edge = inside(i, j)
                        && !(inside(i - 1, j)
                            && inside(i + 1, j)
                            && inside(i, j - 1)
                            && inside(i, j + 1));
                    edge.then(|| {
                        let (cx, cy) = (x0 + i as f64 * c, y0 + j as f64 * c);
                        Rectangle::new([(cx, cy), (cx + c, cy + c)], RGBColor(0, 110, 0).filled())
                    })
                })
            }))
            .map_err(|e| err(&e))?;
        overlay(
            chart,
            run,
            area,
            2,
            RGBAColor(60, 60, 60, 0.5).stroke_width(1),
            3,
        )
    })
}
