//! The paper's figure: normalized reward per iteration (or against environment steps), one
//! line per experiment through the means over seeds, error bars of one standard deviation.

use std::path::Path;

use plotters::prelude::*;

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
/// iteration (BC) is a dashed horizontal line at its level, as the paper draws its baselines.
pub fn plot_svg(
    groups: &[Group],
    x_axis: XAxis,
    title: &str,
    path: &Path,
) -> Result<(), ReportError> {
    if groups.is_empty() {
        return Err(ReportError::NoRuns);
    }
    let x_of = |p: &crate::Point| match x_axis {
        XAxis::Iteration => p.iteration as f64,
        XAxis::EnvSteps => p.env_steps_mean,
    };
    let all = groups.iter().flat_map(|g| &g.points);
    let x_max = all.clone().map(x_of).fold(1.0, f64::max) * 1.02;
    let y_lo = all
        .clone()
        .map(|p| p.normalized_mean - p.normalized_std)
        .fold(0.0, f64::min);
    let y_hi = all
        .map(|p| p.normalized_mean + p.normalized_std)
        .fold(1.0, f64::max);
    let pad = 0.05 * (y_hi - y_lo);
    let (x_desc, y_desc) = (
        match x_axis {
            XAxis::Iteration => "iteration",
            XAxis::EnvSteps => "environment steps",
        },
        "normalized reward (0 = random, 1 = expert)",
    );

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (900, 560)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_error)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..x_max, (y_lo - pad)..(y_hi + pad))
            .map_err(plot_error)?;
        // Whole iterations; steps as 15k, 1.2M.
        let x_labels = match x_axis {
            XAxis::Iteration => (x_max as usize + 1).clamp(2, 12),
            XAxis::EnvSteps => 8,
        };
        let x_format = |x: &f64| match x_axis {
            XAxis::Iteration => format!("{x:.0}"),
            XAxis::EnvSteps if *x >= 1e6 => format!("{:.1}M", x / 1e6),
            XAxis::EnvSteps if *x >= 1e3 => format!("{:.0}k", x / 1e3),
            XAxis::EnvSteps => format!("{x:.0}"),
        };
        chart
            .configure_mesh()
            .x_labels(x_labels)
            .x_label_formatter(&x_format)
            .x_desc(x_desc)
            .y_desc(y_desc)
            .draw()
            .map_err(plot_error)?;
        for (i, g) in groups.iter().enumerate() {
            let (r, g_, b) = TAB10[i % TAB10.len()];
            let color = RGBColor(r, g_, b).to_rgba();
            let seeds = match g.runs.len() {
                1 => "1 seed".to_string(),
                n => format!("{n} seeds"),
            };
            let label = format!("{} ({seeds})", g.label);
            let legend = move |(x, y): (i32, i32)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            };
            if let [only] = g.points.as_slice() {
                let level = only.normalized_mean;
                chart
                    .draw_series(DashedLineSeries::new(
                        vec![(0.0, level), (x_max, level)],
                        8,
                        5,
                        color.stroke_width(2),
                    ))
                    .map_err(plot_error)?
                    .label(label)
                    .legend(legend);
                continue;
            }
            let line: Vec<(f64, f64)> = g
                .points
                .iter()
                .map(|p| (x_of(p), p.normalized_mean))
                .collect();
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(plot_error)?
                .label(label)
                .legend(legend);
            chart
                .draw_series(g.points.iter().map(|p| {
                    ErrorBar::new_vertical(
                        x_of(p),
                        p.normalized_mean - p.normalized_std,
                        p.normalized_mean,
                        p.normalized_mean + p.normalized_std,
                        color.filled(),
                        8,
                    )
                }))
                .map_err(plot_error)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(plot_error)?;
        root.present().map_err(plot_error)?;
    }
    bco_demos::atomic::write_bytes(path, svg.as_bytes())?;
    Ok(())
}
