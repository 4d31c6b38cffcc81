//! The report's figures with plotters, each as PNG (bitmap backend into a buffer, encoded with
//! `png`) and SVG: completion time per operator and interface, the learning curve (success rate
//! and completion time against trial number), and the other metrics per interface and task.
//! Text is drawn with the bundled DejaVu Sans through plotters' `ab_glyph` feature: no system
//! fonts, fontconfig or freetype. Every title says who the operators were and every series
//! carries its n.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::table::{
    METRICS, Summary, TrialRow, interfaces_of, operators_of, population_label, tasks_of,
};

/// DejaVu Sans 2.37 (Bitstream Vera licence, `assets/fonts/LICENSE-DejaVu.txt`).
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

fn register_font() -> Result<(), String> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
            .map_err(|_| "the bundled font does not parse".to_string());
    });
    result
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

type DrawResult = Result<(), String>;

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// x positions of categories 0..n with `groups` dodged series in each.
fn dodge(category: usize, group: usize, groups: usize) -> f64 {
    let width = 0.6;
    if groups <= 1 {
        return category as f64;
    }
    category as f64 - width / 2.0 + width * group as f64 / (groups - 1) as f64
}

fn category_label(names: &[String]) -> impl Fn(&f64) -> String + '_ {
    move |x: &f64| {
        let k = x.round();
        if (x - k).abs() < 0.05 && k >= 0.0 && (k as usize) < names.len() {
            names[k as usize].clone()
        } else {
            String::new()
        }
    }
}

fn upper(values: impl Iterator<Item = f64>) -> f64 {
    let max = values.filter(|v| v.is_finite()).fold(0.0, f64::max);
    if max > 0.0 { max * 1.12 } else { 1.0 }
}

type Chart<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn mean_sd_marker<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    x: f64,
    s: &Summary,
    colour: RGBColor,
) -> DrawResult {
    let sd = if s.sd.is_finite() { s.sd } else { 0.0 };
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(x, s.mean - sd), (x, s.mean + sd)],
            colour.stroke_width(2),
        )))
        .map_err(err)?;
    for y in [s.mean - sd, s.mean + sd] {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x - 0.03, y), (x + 0.03, y)],
                colour.stroke_width(2),
            )))
            .map_err(err)?;
    }
    chart
        .draw_series(std::iter::once(TriangleMarker::new(
            (x, s.mean),
            6,
            colour.filled(),
        )))
        .map_err(err)?;
    Ok(())
}

/// Completion time of every successful trial per operator (dots), interfaces side by side,
/// with each interface's mean and standard deviation per operator.
fn completion_by_operator<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[TrialRow],
) -> DrawResult {
    root.fill(&WHITE).map_err(err)?;
    let operators = operators_of(rows);
    let interfaces = interfaces_of(rows);
    let y_max = upper(rows.iter().filter_map(|r| r.metrics.completion_time_s));
    let title = format!("Completion time per operator — {}", population_label(rows));
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.6f64..(operators.len() as f64 - 0.4), 0f64..y_max)
        .map_err(err)?;
    let labels = category_label(&operators);
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(operators.len() * 4 + 1)
        .x_label_formatter(&labels)
        .x_desc("operator")
        .y_desc("completion time, first motion to success (s)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    for (g, interface) in interfaces.iter().enumerate() {
        let c = colour(g);
        let mut n_total = 0;
        for (k, operator) in operators.iter().enumerate() {
            let values: Vec<f64> = rows
                .iter()
                .filter(|r| &r.operator == operator && &r.interface == interface)
                .filter_map(|r| r.metrics.completion_time_s)
                .collect();
            n_total += values.len();
            let x = dodge(k, g, interfaces.len());
            chart
                .draw_series(values.iter().enumerate().map(|(j, v)| {
                    let jitter = (j as f64 * 0.618).fract() * 0.08 - 0.04;
                    Circle::new((x + jitter, *v), 3, c.stroke_width(1))
                }))
                .map_err(err)?;
            if let Some(s) = Summary::of(&values) {
                mean_sd_marker(&mut chart, x, &s, c)?;
            }
        }
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
            .map_err(err)?
            .label(format!("{interface} (n = {n_total} successful trials)"))
            .legend(move |(x, y)| Circle::new((x, y), 4, c.filled()));
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// Success rate (left) and mean completion time (right) against trial number, per interface.
fn learning_curve<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[TrialRow],
) -> DrawResult {
    root.fill(&WHITE).map_err(err)?;
    let title = format!("Learning curve — {}", population_label(rows));
    let root = root.titled(&title, ("sans-serif", 17)).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let interfaces = interfaces_of(rows);
    let max_trial = rows.iter().map(|r| r.trial).max().unwrap_or(1).max(1);
    let x_range = 0.5f64..(max_trial as f64 + 0.5);
    let y_time = upper(rows.iter().filter_map(|r| r.metrics.completion_time_s));
    for (p, panel) in panels.iter().enumerate() {
        let (y_max, y_desc) = if p == 0 {
            (1.05, "success rate")
        } else {
            (y_time, "mean completion time (s)")
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x_range.clone(), 0f64..y_max)
            .map_err(err)?;
        let trial_label = |x: &f64| {
            if (x - x.round()).abs() < 0.05 {
                format!("{}", x.round())
            } else {
                String::new()
            }
        };
        chart
            .configure_mesh()
            .x_labels((max_trial * 2).min(40) + 1)
            .x_label_formatter(&trial_label)
            .x_desc("trial number (per operator, interface and task)")
            .y_desc(y_desc)
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        for (g, interface) in interfaces.iter().enumerate() {
            let c = colour(g);
            let mut points = Vec::new();
            let mut ns = Vec::new();
            for trial in 1..=max_trial {
                let at: Vec<&TrialRow> = rows
                    .iter()
                    .filter(|r| &r.interface == interface && r.trial == trial)
                    .collect();
                if at.is_empty() {
                    continue;
                }
                let y = if p == 0 {
                    Some(at.iter().filter(|r| r.metrics.success).count() as f64 / at.len() as f64)
                } else {
                    let times: Vec<f64> = at
                        .iter()
                        .filter_map(|r| r.metrics.completion_time_s)
                        .collect();
                    Summary::of(&times).map(|s| s.mean)
                };
                if let Some(y) = y {
                    points.push((trial as f64, y));
                    ns.push(at.len());
                }
            }
            let n_min = ns.iter().copied().min().unwrap_or(0);
            let n_max = ns.iter().copied().max().unwrap_or(0);
            let n_text = if n_min == n_max {
                format!("n = {n_min} per point")
            } else {
                format!("n = {n_min}-{n_max} per point")
            };
            chart
                .draw_series(LineSeries::new(points.clone(), c.stroke_width(2)))
                .map_err(err)?
                .label(format!("{interface} ({n_text})"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
                });
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|&(x, y)| Circle::new((x, y), 4, c.filled())),
                )
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// One panel per metric (besides completion time): mean and standard deviation over successful
/// trials per interface (x) and task (dodged).
fn metrics_panels<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    rows: &[TrialRow],
) -> DrawResult {
    root.fill(&WHITE).map_err(err)?;
    let title = format!(
        "Metrics per interface and task (mean ± SD, successful trials) — {}",
        population_label(rows)
    );
    let root = root.titled(&title, ("sans-serif", 17)).map_err(err)?;
    let metrics: Vec<_> = METRICS
        .iter()
        .filter(|(column, ..)| *column != "completion_time_s")
        .collect();
    let panels = root.split_evenly((2, metrics.len().div_ceil(2)));
    let interfaces = interfaces_of(rows);
    let tasks = tasks_of(rows);
    let labels = category_label(&interfaces);
    for (panel, (column, label, unit, value)) in panels.iter().zip(metrics) {
        let summaries: Vec<(usize, usize, Summary)> = interfaces
            .iter()
            .enumerate()
            .flat_map(|(i, interface)| {
                tasks.iter().enumerate().filter_map(move |(t, task)| {
                    let values: Vec<f64> = rows
                        .iter()
                        .filter(|r| {
                            &r.interface == interface && &r.task == task && r.metrics.success
                        })
                        .filter_map(value)
                        .collect();
                    Summary::of(&values).map(|s| (i, t, s))
                })
            })
            .collect();
        let lo = summaries
            .iter()
            .map(|(_, _, s)| s.mean - if s.sd.is_finite() { s.sd } else { 0.0 })
            .fold(0.0, f64::min);
        let hi = summaries
            .iter()
            .map(|(_, _, s)| s.mean + if s.sd.is_finite() { s.sd } else { 0.0 })
            .fold(0.0, f64::max);
        let span = (hi - lo).max(1e-6);
        let (lo, hi) = (
            if lo < 0.0 { lo - 0.1 * span } else { 0.0 },
            if hi > 0.0 {
                hi + 0.1 * span
            } else {
                0.1 * span
            },
        );
        let caption = if unit.is_empty() {
            (*label).to_string()
        } else {
            format!("{label} ({unit})")
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(caption, ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(50)
            .build_cartesian_2d(-0.6f64..(interfaces.len() as f64 - 0.4), lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(interfaces.len() * 4 + 1)
            .x_label_formatter(&labels)
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(err)?;
        if summaries.is_empty() {
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("no data ({column})"),
                    (-0.3, 0.5 * (lo + hi)),
                    ("sans-serif", 12),
                )))
                .map_err(err)?;
        }
        for (i, t, s) in &summaries {
            let x = dodge(*i, *t, tasks.len());
            mean_sd_marker(&mut chart, x, s, colour(*t))?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("n={}", s.n),
                    (x + 0.03, s.mean),
                    ("sans-serif", 10),
                )))
                .map_err(err)?;
        }
        if tasks.len() > 1 {
            for (t, task) in tasks.iter().enumerate() {
                let c = colour(t);
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                    .map_err(err)?
                    .label(task.clone())
                    .legend(move |(x, y)| TriangleMarker::new((x, y), 5, c.filled()));
            }
            chart
                .configure_series_labels()
                .label_font(("sans-serif", 10))
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

#[derive(Clone, Copy)]
enum Figure {
    CompletionByOperator,
    LearningCurve,
    Metrics,
}

fn draw<DB: DrawingBackend>(
    figure: Figure,
    root: &DrawingArea<DB, Shift>,
    rows: &[TrialRow],
) -> DrawResult {
    match figure {
        Figure::CompletionByOperator => completion_by_operator(root, rows),
        Figure::LearningCurve => learning_curve(root, rows),
        Figure::Metrics => metrics_panels(root, rows),
    }
}

fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), String> {
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder
        .write_header()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    writer
        .write_image_data(rgb)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    writer
        .finish()
        .map_err(|e| format!("{}: {e}", path.display()))
}

fn both(
    dir: &Path,
    name: &str,
    size: (u32, u32),
    rows: &[TrialRow],
    figure: Figure,
) -> Result<Vec<PathBuf>, String> {
    let mut rgb = vec![255u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(figure, &root, rows).map_err(|e| format!("{name}.png: {e}"))?;
    }
    let png_path = dir.join(format!("{name}.png"));
    write_png(&png_path, size.0, size.1, &rgb)?;
    let svg_path = dir.join(format!("{name}.svg"));
    {
        let root = SVGBackend::new(&svg_path, size).into_drawing_area();
        draw(figure, &root, rows).map_err(|e| format!("{name}.svg: {e}"))?;
    }
    Ok(vec![png_path, svg_path])
}

/// Writes every figure into `dir` as PNG and SVG; returns the files.
pub fn write_figures(dir: &Path, rows: &[TrialRow]) -> Result<Vec<PathBuf>, String> {
    register_font()?;
    if rows.is_empty() {
        return Err("no trials to plot".into());
    }
    let mut files = both(
        dir,
        "completion_time_by_operator",
        (1000, 600),
        rows,
        Figure::CompletionByOperator,
    )?;
    files.extend(both(
        dir,
        "learning_curve",
        (1200, 520),
        rows,
        Figure::LearningCurve,
    )?);
    files.extend(both(dir, "metrics", (1400, 720), rows, Figure::Metrics)?);
    Ok(files)
}
