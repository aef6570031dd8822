//! The paper's figure: normalized reward per iteration (or against environment steps), one
//! line per experiment through the means over seeds, error bars of one standard deviation.

use std::path::Path;

use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::{Group, ReportError};

/// What the x axis counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum XAxis {
    /// The learner's iterations (BCO*'s rounds of rollouts, relabelling and retraining).
    Iteration,
    /// Environment interactions (mean over the runs; evaluation episodes not counted).
    EnvSteps,
}

impl std::str::FromStr for XAxis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "iteration" | "iterations" => Ok(Self::Iteration),
            "env-steps" | "steps" => Ok(Self::EnvSteps),
            other => Err(format!(
                "unknown x axis {other:?}: use \"iteration\" or \"env-steps\""
            )),
        }
    }
}

/// Matplotlib's default colours ("tab10"), the ones readers of RL papers know.
const TAB10: [(u8, u8, u8); 10] = [
    (0x1f, 0x77, 0xb4),
    (0xff, 0x7f, 0x0e),
    (0x2c, 0xa0, 0x2c),
    (0xd6, 0x27, 0x28),
    (0x94, 0x67, 0xbd),
    (0x8c, 0x56, 0x4b),
    (0xe3, 0x77, 0xc2),
    (0x7f, 0x7f, 0x7f),
    (0xbc, 0xbd, 0x22),
    (0x17, 0xbe, 0xcf),
];

fn plot_error(e: impl std::fmt::Display) -> ReportError {
    ReportError::Plot(e.to_string())
}

/// Draws `groups` into an SVG file at `path` (written atomically). An experiment with a single
/// iteration (BC) is a dashed horizontal line at its level, as the paper draws its baselines,
/// with its error bar where it sits on the x axis (BCO at its random-policy steps). The legend
/// stands beside the plot, so that no curve is hidden under it however many there are.
///
/// Against environment steps the x axis is logarithmic, as the paper's figure 2 (right) and
/// sample-efficiency plots in the field draw it: the learners' budgets span 10^4 (BCO\*) to
/// 10^6 (GAIL) interactions. A point at zero steps (BCO\*'s iteration 0, from the labeled
/// demonstrations alone) has no place on that axis and is left out of the lines; it stays
/// in the table and the CSV.
pub fn plot_svg(
    groups: &[Group],
    x_axis: XAxis,
    title: &str,
    path: &Path,
) -> Result<(), ReportError> {
    if groups.is_empty() {
        return Err(ReportError::NoRuns);
    }
    let all = groups.iter().flat_map(|g| &g.points);
    let y_lo = all
        .clone()
        .map(|p| p.normalized_mean - p.normalized_std)
        .fold(0.0, f64::min);
    let y_hi = all
        .clone()
        .map(|p| p.normalized_mean + p.normalized_std)
        .fold(1.0, f64::max);
    let pad = 0.05 * (y_hi - y_lo);
    let y_range = (y_lo - pad)..(y_hi + pad);

    let entries: Vec<LegendEntry> = groups
        .iter()
        .enumerate()
        .map(|(i, g)| {
            let (r, g_, b) = TAB10[i % TAB10.len()];
            let seeds = match g.runs.len() {
                1 => "1 seed".to_string(),
                n => format!("{n} seeds"),
            };
            LegendEntry {
                label: format!("{} ({seeds})", g.label),
                color: RGBColor(r, g_, b).to_rgba(),
                dashed: g.points.len() == 1,
            }
        })
        .collect();
    // Text widths are estimated (about 0.55 em a character in sans-serif): the SVG is sized
    // before any font is at hand.
    let longest = entries
        .iter()
        .map(|e| e.label.chars().count())
        .max()
        .unwrap_or(0);
    let legend_w = (longest as u32 * 8 + 60).clamp(160, 480);
    let (width, height) = (PLOT_W + legend_w, 560);
    let title_size = (TITLE_SIZE as f64)
        .min(f64::from(width - 32) / (0.55 * title.chars().count().max(1) as f64))
        .max(11.0);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let body = root
            .titled(title, ("sans-serif", title_size))
            .map_err(plot_error)?;
        let (plot_area, legend_area) = body.split_horizontally(PLOT_W);
        draw_legend(&legend_area, &entries)?;
        let mut builder = ChartBuilder::on(&plot_area);
        builder
            .margin(16)
            .x_label_area_size(45)
            .y_label_area_size(60);
        match x_axis {
            XAxis::Iteration => {
                let x_max = all.map(|p| p.iteration as f64).fold(1.0, f64::max) * 1.02;
                let chart = builder
                    .build_cartesian_2d(0f64..x_max, y_range)
                    .map_err(plot_error)?;
                // Whole iterations.
                let labels = (x_max as usize + 1).clamp(2, 12);
                draw(
                    chart,
                    groups,
                    &entries,
                    |p| Some(p.iteration as f64),
                    (0.0, x_max),
                    labels,
                    "iteration",
                    |x| format!("{x:.0}"),
                )?;
            }
            XAxis::EnvSteps => {
                let steps = all.map(|p| p.env_steps_mean).filter(|x| *x > 0.0);
                let (lo, hi) =
                    steps.fold((f64::INFINITY, 0f64), |(lo, hi), x| (lo.min(x), hi.max(x)));
                // From the decade below the data to the next 1, 2 or 5 times a power of ten
                // above it (GAIL's 10^6 steps end at 2M, not 10M), or to the next whole
                // decade where that would leave fewer than two labelled decades (plotters
                // labels powers of ten only); 1 to 10 when no run has interacted.
                let (lo, hi) = if hi > 0.0 {
                    let lo = 10f64.powf(lo.log10().floor());
                    let top = hi * 1.02;
                    let decade = 10f64.powf(top.log10().floor());
                    let nice = [1.0, 2.0, 5.0, 10.0]
                        .into_iter()
                        .map(|m| m * decade)
                        .find(|x| *x >= top)
                        .unwrap_or(10.0 * decade);
                    let hi = if nice / lo >= 100.0 {
                        nice
                    } else {
                        10f64.powf(top.log10().ceil())
                    };
                    (lo, hi)
                } else {
                    (1.0, 10.0)
                };
                let chart = builder
                    .build_cartesian_2d((lo..hi).log_scale(), y_range)
                    .map_err(plot_error)?;
                let x_of = |p: &crate::Point| Some(p.env_steps_mean).filter(|x| *x > 0.0);
                // Steps as 15k, 1.2M.
                draw(
                    chart,
                    groups,
                    &entries,
                    x_of,
                    (lo, hi),
                    8,
                    "environment steps (log scale)",
                    |x| {
                        if x >= 1e6 {
                            format!("{:.1}M", x / 1e6)
                        } else if x >= 1e3 {
                            format!("{:.0}k", x / 1e3)
                        } else {
                            format!("{x:.0}")
                        }
                    },
                )?;
            }
        }
        root.present().map_err(plot_error)?;
    }
    bco_demos::atomic::write_bytes(path, svg.as_bytes())?;
    Ok(())
}

/// The plot's width; the legend's column is added to it.
const PLOT_W: u32 = 900;
const TITLE_SIZE: u32 = 22;

/// One line of the legend: a group's label, its colour, and whether it is a dashed level.
struct LegendEntry {
    label: String,
    color: RGBAColor,
    dashed: bool,
}

/// The legend in its own column right of the plot, one row per experiment from the top.
fn draw_legend(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    entries: &[LegendEntry],
) -> Result<(), ReportError> {
    let text =
        TextStyle::from(("sans-serif", 14).into_font()).pos(Pos::new(HPos::Left, VPos::Center));
    for (i, e) in entries.iter().enumerate() {
        let (x, y) = (4, 30 + 22 * i as i32);
        let style = e.color.stroke_width(2);
        let segments: &[(i32, i32)] = if e.dashed {
            &[(0, 9), (15, 24)]
        } else {
            &[(0, 24)]
        };
        for (a, b) in segments {
            area.draw(&PathElement::new(vec![(x + a, y), (x + b, y)], style))
                .map_err(plot_error)?;
        }
        area.draw(&Text::new(e.label.clone(), (x + 32, y), text.clone()))
            .map_err(plot_error)?;
    }
    Ok(())
}

/// The mesh, the lines with their error bars, on either x axis. `x_of` places a point, or
/// leaves it out (`None`); `x_span` is the axis' range, over which a single-point
/// experiment's dashed level runs.
#[allow(clippy::too_many_arguments)]
fn draw<'a, 'svg: 'a, X>(
    mut chart: ChartContext<'a, SVGBackend<'svg>, Cartesian2d<X, RangedCoordf64>>,
    groups: &[Group],
    entries: &[LegendEntry],
    x_of: impl Fn(&crate::Point) -> Option<f64>,
    x_span: (f64, f64),
    x_labels: usize,
    x_desc: &str,
    x_format: impl Fn(f64) -> String,
) -> Result<(), ReportError>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    chart
        .configure_mesh()
        .x_labels(x_labels)
        .x_label_formatter(&|x: &f64| x_format(*x))
        .x_desc(x_desc)
        .y_desc("normalized reward (0 = random, 1 = expert)")
        .draw()
        .map_err(plot_error)?;
    for (g, entry) in groups.iter().zip(entries) {
        let color = entry.color;
        let placed: Vec<(f64, &crate::Point)> = g
            .points
            .iter()
            .filter_map(|p| x_of(p).map(|x| (x, p)))
            .collect();
        if let [only] = g.points.as_slice() {
            let level = only.normalized_mean;
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x_span.0, level), (x_span.1, level)],
                    8,
                    5,
                    color.stroke_width(2),
                ))
                .map_err(plot_error)?;
        } else {
            chart
                .draw_series(LineSeries::new(
                    placed.iter().map(|(x, p)| (*x, p.normalized_mean)),
                    color.stroke_width(2),
                ))
                .map_err(plot_error)?;
        }
        chart
            .draw_series(placed.iter().map(|(x, p)| {
                ErrorBar::new_vertical(
                    *x,
                    p.normalized_mean - p.normalized_std,
                    p.normalized_mean,
                    p.normalized_mean + p.normalized_std,
                    color.filled(),
                    8,
                )
            }))
            .map_err(plot_error)?;
    }
    Ok(())
}
