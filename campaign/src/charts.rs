//! Campaign charts: declaration scatter around the true source (along and
//! across the flow), error and time histograms, success rate per scenario
//! with its 95 % interval.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::prelude::*;

use cpt_mission::plot::{fonts_available, PlotError};

use crate::{Row, Stats};

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        why: e.to_string(),
    }
}

/// Every chart of a campaign into `dir`; `baseline` (its name and rows:
/// the same missions flown with another mission file) joins the time
/// chart.
pub fn campaign(
    name: &str,
    rows: &[Row],
    per: &BTreeMap<String, Stats>,
    radius_m: f64,
    dir: &Path,
    baseline: Option<(&str, &[Row])>,
) -> Result<(), PlotError> {
    fonts_available();
    scatter(rows, radius_m, &dir.join("declarations.png"))?;
    histogram(
        rows.iter().filter_map(|r| r.error_m),
        "declaration error (m)",
        &dir.join("errors.png"),
    )?;
    let mut sets = vec![(name, rows)];
    sets.extend(baseline);
    time_cdf(&sets, radius_m, &dir.join("time_to_declare.png"))?;
    success(
        per,
        "success rate per scenario (95 % Wilson interval)",
        &dir.join("success.png"),
    )
}

fn scatter(rows: &[Row], radius_m: f64, path: &Path) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (900, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    // Every declaration against its matched true source (rows read back
    // from shards of older files carry only the first's error).
    let pts: Vec<(f64, f64, &str)> = rows
        .iter()
        .flat_map(|r| {
            let first = r
                .error_cross_flow_m
                .zip(r.error_along_flow_m)
                .filter(|_| r.declaration_offsets_m.is_empty());
            first
                .into_iter()
                .chain(r.declaration_offsets_m.iter().map(|&(a, c)| (c, a)))
                .map(|(c, a)| (c, a, r.scenario.as_str()))
        })
        .collect();
    let lim = pts
        .iter()
        .map(|p| p.0.abs().max(p.1.abs()))
        .fold(radius_m * 2.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .margin(15)
        .caption(
            "each declared source relative to its true source",
            ("sans-serif", 22),
        )
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(-lim..lim, -lim..lim)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("across the flow (m)")
        .y_desc("along the flow (m, downflow positive)")
        .draw()
        .map_err(|e| err(path, e))?;
    let circle: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let a = i as f64 / 100.0 * std::f64::consts::TAU;
            (radius_m * a.cos(), radius_m * a.sin())
        })
        .collect();
    chart
        .draw_series(LineSeries::new(circle, GREEN.stroke_width(2)))
        .map_err(|e| err(path, e))?;
    let mut names: Vec<&str> = pts.iter().map(|p| p.2).collect();
    names.sort_unstable();
    names.dedup();
    for (i, name) in names.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(
                pts.iter()
                    .filter(|p| p.2 == *name)
                    .map(|p| Circle::new((p.0, p.1), 4, c.filled())),
            )
            .map_err(|e| err(path, e))?
            .label(*name)
            .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
    }
    chart
        .draw_series([Cross::new((0.0, 0.0), 8, BLACK.stroke_width(2))])
        .map_err(|e| err(path, e))?;
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

fn histogram(values: impl Iterator<Item = f64>, what: &str, path: &Path) -> Result<(), PlotError> {
    let v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let max = v.iter().copied().fold(1.0, f64::max);
    let bins = 30usize;
    let width = max / bins as f64;
    let mut counts = vec![0u32; bins];
    for x in &v {
        counts[((x / width) as usize).min(bins - 1)] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(1).max(1);
    let mut chart = ChartBuilder::on(&root)
        .margin(15)
        .caption(format!("{what}: {} missions", v.len()), ("sans-serif", 22))
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max, 0u32..top + 1)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(what)
        .y_desc("missions")
        .draw()
        .map_err(|e| err(path, e))?;
    chart
        .draw_series(counts.iter().enumerate().map(|(i, c)| {
            let x0 = i as f64 * width;
            Rectangle::new([(x0, 0), (x0 + width, *c)], PALETTE[0].filled())
        }))
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// The share of missions that had declared (their first declaration) by
/// each time, one curve per named set of rows, and beside it (thin) the
/// share whose declaration lay within `radius_m`. Over every mission: a
/// curve that levels off below 100 % is the missions that never declared
/// (or, thin, never declared within the radius).
fn time_cdf(sets: &[(&str, &[Row])], radius_m: f64, path: &Path) -> Result<(), PlotError> {
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let times = |rows: &[Row], within: bool| {
        let mut t: Vec<f64> = rows
            .iter()
            .filter(|r| !within || r.error_m.is_some_and(|e| e <= radius_m))
            .filter_map(|r| r.time_to_declare_s)
            .filter(|t| t.is_finite())
            .collect();
        t.sort_by(f64::total_cmp);
        t
    };
    let curves: Vec<(&str, usize, Vec<f64>, Vec<f64>)> = sets
        .iter()
        .map(|(name, rows)| (*name, rows.len(), times(rows, false), times(rows, true)))
        .collect();
    let max = curves
        .iter()
        .filter_map(|c| c.2.last().copied())
        .fold(1.0, f64::max)
        * 1.05;
    let caption = curves
        .iter()
        .map(|(name, n, t, _)| {
            // The median of the declared missions: bench.json's p50.
            let median = crate::Spread::of(t.iter().map(|x| Some(*x)))
                .p50
                .map_or("-".to_string(), |m| format!("{m:.0} s"));
            let declared = t.len() as f64 / (*n).max(1) as f64 * 100.0;
            format!("{name}: median {median}, {declared:.1} % declared")
        })
        .collect::<Vec<_>>()
        .join(", ");
    let mut chart = ChartBuilder::on(&root)
        .margin(15)
        .caption(format!("time to declare ({caption})"), ("sans-serif", 20))
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..max, 0.0..100.0)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("mission time (s)")
        .y_desc("missions declared (%)")
        .draw()
        .map_err(|e| err(path, e))?;
    // A step per declaration, held to the chart's end.
    let steps = |t: &[f64], n: f64| {
        let mut pts = vec![(0.0, 0.0)];
        for (k, &x) in t.iter().enumerate() {
            pts.push((x, k as f64 / n * 100.0));
            pts.push((x, (k + 1) as f64 / n * 100.0));
        }
        pts.push((max, t.len() as f64 / n * 100.0));
        pts
    };
    for (i, (name, n, all, within)) in curves.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let n = (*n).max(1) as f64;
        chart
            .draw_series(LineSeries::new(steps(all, n), c.stroke_width(3)))
            .map_err(|e| err(path, e))?
            .label(format!("{name}: declared ({} missions)", n as usize))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        chart
            .draw_series(LineSeries::new(
                steps(within, n),
                c.mix(0.6).stroke_width(1),
            ))
            .map_err(|e| err(path, e))?
            .label(format!("{name}: declared within {radius_m} m"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.mix(0.6).stroke_width(1))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

/// Success rate with its 95 % Wilson interval, one bar per entry of `per`
/// (a scenario, a sweep point), under `caption`.
pub fn success(per: &BTreeMap<String, Stats>, caption: &str, path: &Path) -> Result<(), PlotError> {
    fonts_available();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let n = per.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .margin(15)
        .caption(caption, ("sans-serif", 22))
        .x_label_area_size(60)
        .y_label_area_size(55)
        // A segmented axis of 0..=last: one slot per bar, labelled at its
        // centre.
        .build_cartesian_2d((0..n - 1).into_segmented(), 0.0..100.0)
        .map_err(|e| err(path, e))?;
    let names: Vec<&String> = per.keys().collect();
    chart
        .configure_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| match x {
            SegmentValue::CenterOf(i) => names.get(*i).map_or(String::new(), |s| s.to_string()),
            _ => String::new(),
        })
        .y_desc("success (%)")
        .draw()
        .map_err(|e| err(path, e))?;
    for (i, s) in per.values().enumerate() {
        let mut bar = Rectangle::new(
            [
                (SegmentValue::Exact(i), 0.0),
                (SegmentValue::Exact(i + 1), s.success_rate * 100.0),
            ],
            PALETTE[i % PALETTE.len()].filled(),
        );
        bar.set_margin(0, 0, 12, 12);
        chart.draw_series([bar]).map_err(|e| err(path, e))?;
        chart
            .draw_series([PathElement::new(
                vec![
                    (SegmentValue::CenterOf(i), s.success_ci95[0] * 100.0),
                    (SegmentValue::CenterOf(i), s.success_ci95[1] * 100.0),
                ],
                BLACK.stroke_width(2),
            )])
            .map_err(|e| err(path, e))?;
    }
    root.present().map_err(|e| err(path, e))
}
