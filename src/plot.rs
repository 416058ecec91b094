//! Training curves as PNG, drawn in Rust with plotters (fonts embedded: no system fonts needed).

use std::path::Path;
use std::sync::Once;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::error::{Error, Result};
use crate::metrics::{EpisodeRow, EvalRow};

/// Episodes in the moving mean.
pub const WINDOW: usize = 100;
/// At most this many raw score points are drawn (evenly subsampled).
const MAX_POINTS: usize = 4000;

/// The caption's font size: 22 px, smaller for a title too long to fit the 1200 px of a
/// figure at it (a run's title is its config, 200 characters with every flag; a sans-serif
/// character is about half its size wide).
fn caption_size(title: &str) -> f64 {
    (2.0 * 1150.0 / title.chars().count().max(1) as f64).clamp(10.0, 22.0)
}

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            epaint_default_fonts::UBUNTU_LIGHT,
        );
    });
}

fn err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::invalid(format!("{}: cannot draw the plot: {e}", path.display()))
}

/// The series legend, upper left, as both charts draw it.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    font_size: u32,
    path: &Path,
) -> Result<()> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", font_size))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(path, e))
}

/// Points (episode, value) of one curve.
pub type Curve = Vec<(f64, f64)>;

/// Moving mean over `WINDOW` episodes and running max of the scores, per episode.
pub fn curves(rows: &[EpisodeRow]) -> (Curve, Curve) {
    let mut mean = Vec::with_capacity(rows.len());
    let mut max = Vec::with_capacity(rows.len());
    let (mut sum, mut best) = (0.0f64, 0u32);
    for (i, r) in rows.iter().enumerate() {
        sum += r.score as f64;
        if i >= WINDOW {
            sum -= rows[i - WINDOW].score as f64;
        }
        best = best.max(r.score);
        let n = (i + 1).min(WINDOW) as f64;
        mean.push((r.episode as f64, sum / n));
        max.push((r.episode as f64, best as f64));
    }
    (mean, max)
}

/// At most this many points of a line are drawn: about one per pixel column. plotters draws a
/// line 2 px wide as a polygon around each segment, and segments much shorter than a pixel
/// (16,000 episodes over 1,100 px) leave gaps where the line is steep.
const MAX_LINE_POINTS: usize = 1000;

/// Every `len / max`-th point of `points` (rounded up) and the last one.
fn thinned(points: Vec<(f64, f64)>, max: usize) -> Vec<(f64, f64)> {
    let stride = points.len().div_ceil(max).max(1);
    if stride == 1 {
        return points;
    }
    let last = points.len() - 1;
    points
        .into_iter()
        .enumerate()
        .filter(|&(i, _)| i % stride == 0 || i == last)
        .map(|(_, p)| p)
        .collect()
}

/// One run's curves: score per episode, its moving mean and running max, and the evaluations.
pub fn training_plot(
    rows: &[EpisodeRow],
    evals: &[EvalRow],
    title: &str,
    path: &Path,
) -> Result<()> {
    if rows.is_empty() {
        return Err(Error::invalid(format!(
            "{}: no training episodes to plot",
            path.display()
        )));
    }
    fonts();
    let (mean, max) = curves(rows);
    let last = rows.last().unwrap().episode as f64;
    let top = max
        .last()
        .unwrap()
        .1
        .max(evals.iter().map(|e| e.mean + e.std).fold(1.0, f64::max));
    let root = BitMapBackend::new(path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", caption_size(title)))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..last.max(1.0), 0.0..top * 1.05)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc("score (pipes passed)")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(path, e))?;
    let stride = rows.len().div_ceil(MAX_POINTS);
    chart
        .draw_series(rows.iter().step_by(stride).map(|r| {
            Circle::new(
                (r.episode as f64, r.score as f64),
                1,
                RGBColor(170, 170, 170).filled(),
            )
        }))
        .map_err(|e| err(path, e))?
        .label("score")
        .legend(|(x, y)| Circle::new((x + 10, y), 3, RGBColor(170, 170, 170).filled()));
    chart
        .draw_series(LineSeries::new(
            thinned(mean, MAX_LINE_POINTS),
            BLUE.stroke_width(2),
        ))
        .map_err(|e| err(path, e))?
        .label(format!("mean of the last {WINDOW}"))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_series(LineSeries::new(
            thinned(max, MAX_LINE_POINTS),
            RED.stroke_width(2),
        ))
        .map_err(|e| err(path, e))?
        .label("running max")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    if !evals.is_empty() {
        let green = RGBColor(0, 140, 60);
        chart
            .draw_series(evals.iter().map(|e| {
                ErrorBar::new_vertical(
                    e.episode as f64,
                    (e.mean - e.std).max(0.0),
                    e.mean,
                    e.mean + e.std,
                    green.stroke_width(2),
                    10,
                )
            }))
            .map_err(|e| err(path, e))?
            .label("evaluation mean ± std")
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, green.filled()));
    }
    legend(&mut chart, 15, path)?;
    root.present().map_err(|e| err(path, e))
}

/// Several runs' moving means on one chart (the paper experiment's figure).
pub fn comparison_plot(
    series: &[(String, Vec<EpisodeRow>)],
    title: &str,
    path: &Path,
) -> Result<()> {
    fonts();
    let all: Vec<(String, Vec<(f64, f64)>)> = series
        .iter()
        .map(|(name, rows)| (name.clone(), thinned(curves(rows).0, MAX_LINE_POINTS)))
        .collect();
    let last = all
        .iter()
        .flat_map(|s| s.1.last())
        .map(|p| p.0)
        .fold(1.0, f64::max);
    let top = all
        .iter()
        .flat_map(|s| s.1.iter())
        .map(|p| p.1)
        .fold(1.0, f64::max);
    let root = BitMapBackend::new(path, (1200, 750)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", caption_size(title)))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..last, 0.0..top * 1.05)
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("training episode")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_desc(format!("score, mean of the last {WINDOW}"))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(path, e))?;
    for (i, (name, points)) in all.into_iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    legend(&mut chart, 14, path)?;
    root.present().map_err(|e| err(path, e))
}

/// One point estimate with its interval per label, side by side (a sweep's IQM of each variant
/// with its 95% bootstrap interval): `(label, value, low, high)`.
pub fn interval_plot(
    points: &[(String, f64, f64, f64)],
    title: &str,
    y: &str,
    path: &Path,
) -> Result<()> {
    fonts();
    let top = points.iter().map(|p| p.3).fold(1.0, f64::max);
    let n = points.len().max(1);
    let root = BitMapBackend::new(path, (600 + 120 * n as u32, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", caption_size(title)))
        .margin(15)
        .x_label_area_size(60)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..top * 1.1)
        .map_err(|e| err(path, e))?;
    let labels: Vec<String> = points.iter().map(|p| p.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let k = x.round();
            if (x - k).abs() < 1e-6 && k >= 0.0 {
                labels.get(k as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(y)
        .draw()
        .map_err(|e| err(path, e))?;
    chart
        .draw_series(points.iter().enumerate().map(|(k, p)| {
            ErrorBar::new_vertical(k as f64, p.2, p.1, p.3, BLUE.stroke_width(2), 16)
        }))
        .map_err(|e| err(path, e))?;
    chart
        .draw_series(
            points
                .iter()
                .enumerate()
                .map(|(k, p)| Circle::new((k as f64, p.1), 5, BLUE.filled())),
        )
        .map_err(|e| err(path, e))?;
    root.present().map_err(|e| err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinned_lines_keep_their_ends_and_at_most_one_point_a_stride() {
        let points: Vec<(f64, f64)> = (0..16_000).map(|i| (i as f64, (i % 7) as f64)).collect();
        let thin = thinned(points.clone(), 1000);
        assert_eq!(thin.len(), 1001);
        assert_eq!(thin[0], points[0]);
        assert_eq!(thin[1], points[16]);
        assert_eq!(*thin.last().unwrap(), points[15_999]);
        let short = points[..900].to_vec();
        assert_eq!(thinned(short.clone(), 1000), short);
    }
}
