//! The plot of error against run time: one log-log panel per scenario, a line per solver,
//! variant and start (points at the budgets), the quantisation floor and 1.2x it as
//! horizontal references. Drawn as SVG by plotters.

use plotters::prelude::*;

use crate::error::{BenchError, Result};
use crate::report::Report;

fn colour(solver: &str, variant: &str) -> RGBColor {
    match (solver, variant) {
        ("fast", "full") => RGBColor(31, 119, 180),
        ("fast", _) => RGBColor(127, 180, 230),
        ("dr", "full") => RGBColor(214, 39, 40),
        ("dr", _) => RGBColor(240, 140, 130),
        ("scipy", _) => RGBColor(44, 160, 44),
        _ => RGBColor(120, 120, 120),
    }
}

fn plot_err(e: impl std::fmt::Display) -> BenchError {
    BenchError::Plot(e.to_string())
}

/// The plot of `report` as an SVG document.
pub fn svg(report: &Report) -> Result<String> {
    let names: Vec<&str> = report
        .scenarios
        .iter()
        .map(|s| s.scenario.as_str())
        .collect();
    if names.is_empty() {
        return Err(BenchError::Plot("no scenarios to plot".into()));
    }
    let cols = names.len().min(3);
    let rows = names.len().div_ceil(cols);
    let mut out = String::new();
    {
        let root = SVGBackend::with_string(&mut out, (480 * cols as u32, 360 * rows as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let panels = root.split_evenly((rows, cols));
        for (panel, summary) in panels.iter().zip(&report.scenarios) {
            let runs: Vec<_> = report
                .runs
                .iter()
                .filter(|r| r.scenario == summary.scenario && r.seconds > 0.0 && r.rms_mm > 0.0)
                .collect();
            if runs.is_empty() {
                continue;
            }
            let floor = summary.baselines.floor_mm.max(1e-3);
            let (mut x0, mut x1) = (f64::INFINITY, 0.0f64);
            let (mut y0, mut y1) = (floor, 1.2 * floor);
            for r in &runs {
                x0 = x0.min(r.seconds);
                x1 = x1.max(r.seconds);
                y0 = y0.min(r.rms_mm);
                y1 = y1.max(r.rms_mm);
            }
            let (x0, x1) = (x0 / 1.5, x1 * 1.5);
            let (y0, y1) = (y0 / 1.3, y1 * 1.3);
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!("{} ({} modules)", summary.scenario, summary.modules),
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(34)
                .y_label_area_size(50)
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("wall time, s")
                .y_desc("RMS vertex error, mm")
                .x_label_formatter(&|v| format!("{v:.0e}"))
                .y_label_formatter(&|v| format!("{v:.3}"))
                .draw()
                .map_err(plot_err)?;
            for (level, label) in [(floor, "floor"), (1.2 * floor, "1.2x floor")] {
                chart
                    .draw_series(LineSeries::new(
                        vec![(x0, level), (x1, level)],
                        BLACK.mix(if label == "floor" { 0.6 } else { 0.3 }),
                    ))
                    .map_err(plot_err)?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.5))
                    });
            }
            let mut keys: Vec<(&str, &str, &str)> = Vec::new();
            for r in &runs {
                let k = (r.solver.as_str(), r.variant.as_str(), r.start.as_str());
                if !keys.contains(&k) {
                    keys.push(k);
                }
            }
            for (solver, variant, start) in keys {
                let mut pts: Vec<(f64, f64, Option<usize>)> = runs
                    .iter()
                    .filter(|r| r.solver == solver && r.variant == variant && r.start == start)
                    .map(|r| (r.seconds, r.rms_mm, r.budget))
                    .collect();
                // Budget order; scipy's default budget last.
                pts.sort_by_key(|p| p.2.unwrap_or(usize::MAX));
                let c = colour(solver, variant);
                let style = if start == "warm" {
                    c.stroke_width(1)
                } else {
                    c.stroke_width(2)
                };
                let line: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.1)).collect();
                chart
                    .draw_series(LineSeries::new(line.clone(), style))
                    .map_err(plot_err)?
                    .label(format!("{solver} {variant} {start}"))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
                chart
                    .draw_series(line.into_iter().map(|p| {
                        let s = if start == "warm" {
                            c.stroke_width(1)
                        } else {
                            c.filled()
                        };
                        Circle::new(p, 3, s)
                    }))
                    .map_err(plot_err)?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 11))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .draw()
                .map_err(plot_err)?;
        }
        root.present().map_err(plot_err)?;
    }
    Ok(out)
}
