//! The report's figures, each written as SVG and PNG from one drawing function per figure.

use std::path::Path;

use agents::Algo;
use anyhow::{anyhow, Result};
use fetch_env::Task;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::{study, Groups, Setup, Timing, ALGOS, TASKS};

/// Trailing mean window of the curves: the same 5 epochs as "first epoch whose 5-epoch mean".
const SMOOTH: usize = 5;

fn colour(algo: Algo) -> RGBColor {
    match algo {
        Algo::Ddpg => RGBColor(31, 119, 180),
        Algo::Td3 => RGBColor(255, 127, 14),
        Algo::Sac => RGBColor(44, 160, 44),
    }
}

/// Per epoch: (epoch, median, min, max) over seeds of the smoothed success.
type Band = Vec<(f64, f64, f64, f64)>;

fn band(groups: &Groups, setup: &Setup, task: Task, algo: Algo) -> Band {
    let Some(runs) = groups.get(&(setup.clone(), task, algo)) else {
        return Vec::new();
    };
    let curves: Vec<Vec<f64>> = runs
        .iter()
        .map(|r| {
            let s: Vec<f64> = r.epochs.iter().map(|m| m.success_rate).collect();
            (0..s.len())
                .map(|i| {
                    let w = &s[i.saturating_sub(SMOOTH - 1)..=i];
                    w.iter().sum::<f64>() / w.len() as f64
                })
                .collect()
        })
        .collect();
    let longest = curves.iter().map(Vec::len).max().unwrap_or(0);
    (0..longest)
        .map(|i| {
            let mut v: Vec<f64> = curves.iter().filter_map(|c| c.get(i).copied()).collect();
            let (lo, hi) = (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            );
            let med = super::median(&mut v).unwrap_or(0.0);
            ((i + 1) as f64, med, lo, hi)
        })
        .collect()
}

fn task_title(task: Task) -> &'static str {
    match task {
        Task::Reach => "Reach",
        Task::Push => "Push",
        Task::Slide => "Slide",
        Task::PickAndPlace => "Pick-and-Place",
    }
}

fn success_panel<'a, DB: DrawingBackend + 'a>(
    area: &'a DrawingArea<DB, Shift>,
    groups: &Groups,
    setup: &Setup,
    task: Task,
) -> Result<(), Box<dyn std::error::Error + 'a>>
where
    DB::ErrorType: 'static,
{
    let bands: Vec<(Algo, Band)> = ALGOS
        .iter()
        .map(|&a| (a, band(groups, setup, task, a)))
        .collect();
    let x_max = bands
        .iter()
        .flat_map(|(_, b)| b.last().map(|p| p.0))
        .fold(10.0, f64::max);
    let mut chart = ChartBuilder::on(area)
        .caption(task_title(task), ("sans-serif", 22))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..x_max, 0f64..1.02)?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("success rate")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    if bands.iter().all(|(_, b)| b.is_empty()) {
        chart.draw_series(std::iter::once(Text::new(
            "no runs yet",
            (x_max * 0.4, 0.5),
            ("sans-serif", 20),
        )))?;
        return Ok(());
    }
    for (algo, b) in &bands {
        if b.is_empty() {
            continue;
        }
        let c = colour(*algo);
        let mut poly: Vec<(f64, f64)> = b.iter().map(|p| (p.0, p.3)).collect();
        poly.extend(b.iter().rev().map(|p| (p.0, p.2)));
        chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18).filled())))?;
        let seeds = groups
            .get(&(setup.clone(), task, *algo))
            .map_or(0, Vec::len);
        chart
            .draw_series(LineSeries::new(
                b.iter().map(|p| (p.0, p.1)),
                c.stroke_width(2),
            ))?
            .label(format!(
                "{} ({seeds} seed{})",
                algo.to_string().to_uppercase(),
                if seeds == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Draws `f` into `out/name.svg` and `out/name.png`.
macro_rules! both {
    ($out:expr, $name:expr, $size:expr, |$area:ident| $body:expr) => {{
        let svg = $out.join(format!("{}.svg", $name));
        let png = $out.join(format!("{}.png", $name));
        {
            let $area = SVGBackend::new(&svg, $size).into_drawing_area();
            $area
                .fill(&WHITE)
                .map_err(|e| anyhow!("{}: {e:?}", svg.display()))?;
            $body.map_err(|e| anyhow!("{}: {e}", svg.display()))?;
            $area
                .present()
                .map_err(|e| anyhow!("{}: {e:?}", svg.display()))?;
        }
        {
            let $area = BitMapBackend::new(&png, $size).into_drawing_area();
            $area
                .fill(&WHITE)
                .map_err(|e| anyhow!("{}: {e:?}", png.display()))?;
            $body.map_err(|e| anyhow!("{}: {e}", png.display()))?;
            $area
                .present()
                .map_err(|e| anyhow!("{}: {e:?}", png.display()))?;
        }
        Ok(())
    }};
}

/// The study's Figures 2–5 in one: a 2×2 grid of tasks.
pub fn success_grid(groups: &Groups, setup: &Setup, out: &Path, name: &str) -> Result<()> {
    both!(out, name, (1400, 1000), |root| {
        let title = format!("fetchrl + HER, {}: test success (median over seeds, min–max band, {SMOOTH}-epoch mean)", setup.title());
        let root = root
            .titled(&title, ("sans-serif", 24))
            .map_err(|e| anyhow!("{e:?}"))?;
        let panels = root.split_evenly((2, 2));
        let mut r: Result<(), String> = Ok(());
        for (area, task) in panels.iter().zip(TASKS) {
            if let Err(e) = success_panel(area, groups, setup, task) {
                r = Err(e.to_string());
                break;
            }
        }
        r
    })
}

/// One task's curves, as the study draws each of its Figures 2–5.
pub fn success_task(
    groups: &Groups,
    setup: &Setup,
    task: Task,
    out: &Path,
    name: &str,
) -> Result<()> {
    both!(out, name, (900, 640), |root| {
        let root = root
            .titled(&setup.title(), ("sans-serif", 18))
            .map_err(|e| anyhow!("{e:?}"))?;
        success_panel(&root, groups, setup, task).map_err(|e| e.to_string())
    })
}

/// Seconds per epoch: ours (solid) beside the study's (Table 1 / 400, hatched lighter), per task
/// and algorithm (the study's Figure 6).
pub fn epoch_times(times: &[Timing], out: &Path, name: &str) -> Result<()> {
    let y_max = times
        .iter()
        .map(|t| {
            t.epoch_s
                .unwrap_or(0.0)
                .max(study::of(t.task, t.algo).total_s / study::EPOCHS as f64)
        })
        .fold(1.0, f64::max);
    // Room above the tallest bar for the task names, and above those for the legend.
    let (label_y, y_max) = (y_max * 1.08, y_max * 1.45);
    both!(out, name, (1100, 600), |root| {
        (|| -> Result<(), Box<dyn std::error::Error + '_>> {
            let mut chart = ChartBuilder::on(&root)
                .caption(
                    "Seconds per epoch: fetchrl (solid) vs the study (light)",
                    ("sans-serif", 22),
                )
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(56)
                .build_cartesian_2d(0f64..4.0, 0f64..y_max)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(0)
                .y_desc("seconds per epoch")
                .draw()?;
            for (ti, task) in TASKS.iter().enumerate() {
                chart.draw_series(std::iter::once(Text::new(
                    task_title(*task),
                    (ti as f64 + 0.38, label_y),
                    ("sans-serif", 18),
                )))?;
                for (ai, algo) in ALGOS.iter().enumerate() {
                    let c = colour(*algo);
                    let x0 = ti as f64 + 0.08 + ai as f64 * 0.28;
                    let ours = times
                        .iter()
                        .find(|t| t.task == *task && t.algo == *algo)
                        .and_then(|t| t.epoch_s);
                    let theirs = study::of(*task, *algo).total_s / study::EPOCHS as f64;
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0 + 0.12, 0.0), (x0 + 0.24, theirs)],
                        c.mix(0.3).filled(),
                    )))?;
                    if let Some(s) = ours {
                        chart.draw_series(std::iter::once(Rectangle::new(
                            [(x0, 0.0), (x0 + 0.12, s)],
                            c.filled(),
                        )))?;
                        chart.draw_series(std::iter::once(Text::new(
                            format!("{s:.1}"),
                            (x0, s + y_max * 0.01),
                            ("sans-serif", 13),
                        )))?;
                    }
                }
            }
            for algo in ALGOS {
                let c = colour(algo);
                chart
                    .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
                    .label(algo.to_string().to_uppercase())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled())
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .margin(30)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
            Ok(())
        })()
        .map_err(|e| e.to_string())
    })
}

/// The study's "stability" per task and algorithm for one setup: the swing once solved (solid,
/// median over seeds) beside the spread of the test success over seeds (light).
pub fn stability(groups: &Groups, setup: &Setup, out: &Path, name: &str) -> Result<()> {
    let cell = |task: Task, algo: Algo| {
        groups
            .get(&(setup.clone(), task, algo))
            .map(|runs| super::stability(runs))
    };
    let y_max = TASKS
        .iter()
        .flat_map(|t| ALGOS.iter().map(move |a| (*t, *a)))
        .filter_map(|(t, a)| cell(t, a))
        .flat_map(|s| [s.swing.unwrap_or(0.0), s.spread.unwrap_or(0.0)])
        .fold(0.2, f64::max);
    let (label_y, y_max) = (y_max * 1.08, y_max * 1.45);
    let caption = format!(
        "Stability, {}: swing once solved (solid) and spread over seeds (light)",
        setup.title()
    );
    both!(out, name, (1100, 600), |root| {
        (|| -> Result<(), Box<dyn std::error::Error + '_>> {
            let mut chart = ChartBuilder::on(&root)
                .caption(&caption, ("sans-serif", 22))
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(56)
                .build_cartesian_2d(0f64..4.0, 0f64..y_max)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(0)
                .y_desc("test success: mean change a epoch / max − min")
                .draw()?;
            for (ti, task) in TASKS.iter().enumerate() {
                chart.draw_series(std::iter::once(Text::new(
                    task_title(*task),
                    (ti as f64 + 0.38, label_y),
                    ("sans-serif", 18),
                )))?;
                for (ai, algo) in ALGOS.iter().enumerate() {
                    let Some(s) = cell(*task, *algo) else {
                        continue;
                    };
                    let c = colour(*algo);
                    let x0 = ti as f64 + 0.08 + ai as f64 * 0.28;
                    if let Some(spread) = s.spread {
                        chart.draw_series(std::iter::once(Rectangle::new(
                            [(x0 + 0.12, 0.0), (x0 + 0.24, spread)],
                            c.mix(0.3).filled(),
                        )))?;
                    }
                    if let Some(swing) = s.swing {
                        chart.draw_series(std::iter::once(Rectangle::new(
                            [(x0, 0.0), (x0 + 0.12, swing)],
                            c.filled(),
                        )))?;
                        chart.draw_series(std::iter::once(Text::new(
                            format!("{swing:.2}"),
                            (x0, swing + y_max * 0.01),
                            ("sans-serif", 13),
                        )))?;
                    }
                }
            }
            for algo in ALGOS {
                let c = colour(algo);
                chart
                    .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())?
                    .label(algo.to_string().to_uppercase())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 15, y + 5)], c.filled())
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .margin(30)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()?;
            Ok(())
        })()
        .map_err(|e| e.to_string())
    })
}
