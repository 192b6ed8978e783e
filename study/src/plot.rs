//! `fetchrl plot`: learning curves of one or more runs (their `metrics.jsonl`) as an SVG, one line
//! per run, so a comparison like the study's figures is one command.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use plotters::prelude::*;
use run_dir::EpochMetrics;

#[derive(Debug, Args)]
pub struct PlotArgs {
    /// Run directories (or metrics.jsonl files); each becomes one line, labelled by its name.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Where the SVG goes.
    #[arg(long, default_value = "curves.svg")]
    pub out: PathBuf,
    /// What the y axis shows.
    #[arg(long, value_enum, default_value_t = Metric::SuccessRate)]
    pub metric: Metric,
    /// What the x axis shows.
    #[arg(long, value_enum, default_value_t = XAxis::Epoch)]
    pub x: XAxis,
    /// Plot title (default: the metric).
    #[arg(long)]
    pub title: Option<String>,
    /// Smooth each line with a trailing mean over this many epochs (1 = raw).
    #[arg(long, default_value_t = 1)]
    pub smooth: usize,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Metric {
    SuccessRate,
    MeanFinalDistance,
    QMean,
    CriticLoss,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum XAxis {
    Epoch,
    /// Training wall time in minutes.
    WallMin,
    EnvSteps,
}

impl Metric {
    fn field(self) -> &'static str {
        match self {
            Metric::SuccessRate => "success_rate",
            Metric::MeanFinalDistance => "mean_final_distance",
            Metric::QMean => "q_mean",
            Metric::CriticLoss => "critic_loss",
        }
    }
    fn value(self, m: &EpochMetrics) -> f64 {
        match self {
            Metric::SuccessRate => m.success_rate,
            Metric::MeanFinalDistance => m.mean_final_distance,
            Metric::QMean => m.q_mean,
            Metric::CriticLoss => m.critic_loss,
        }
    }
}

impl XAxis {
    fn value(self, m: &EpochMetrics) -> f64 {
        match self {
            XAxis::Epoch => m.epoch as f64,
            XAxis::WallMin => m.wall_s / 60.0,
            XAxis::EnvSteps => m.env_steps as f64,
        }
    }
    fn label(self) -> &'static str {
        match self {
            XAxis::Epoch => "epoch",
            XAxis::WallMin => "training wall time (min)",
            XAxis::EnvSteps => "env steps",
        }
    }
}

/// One run's curve.
struct Curve {
    label: String,
    points: Vec<(f64, f64)>,
}

fn read_curve(path: &Path, metric: Metric, x: XAxis, smooth: usize) -> Result<Curve> {
    let dir = if path.is_dir() {
        path
    } else if path
        .file_name()
        .is_some_and(|n| n == run_dir::metrics::FILE)
    {
        path.parent().unwrap_or(Path::new("."))
    } else {
        bail!(
            "{}: neither a run directory nor its {}",
            path.display(),
            run_dir::metrics::FILE
        );
    };
    let raw: Vec<(f64, f64)> = run_dir::metrics::read(dir)?
        .iter()
        .map(|m| (x.value(m), metric.value(m)))
        .collect();
    if raw.is_empty() {
        bail!("{}: no epochs", run_dir::metrics::path(dir).display());
    }
    let k = smooth.max(1);
    let points = (0..raw.len())
        .map(|i| {
            let window = &raw[i.saturating_sub(k - 1)..=i];
            let mean = window.iter().map(|p| p.1).sum::<f64>() / window.len() as f64;
            (raw[i].0, mean)
        })
        .collect();
    let label = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string());
    Ok(Curve { label, points })
}

/// A TrueType font for the labels (plotters draws no text without one).
pub fn load_font() -> Result<&'static [u8]> {
    let mut candidates: Vec<PathBuf> = std::env::var_os("FETCHRL_FONT")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    candidates.extend(
        [
            "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/TTF/DejaVuSans.ttf",
            "/usr/share/fonts/dejavu/DejaVuSans.ttf",
            "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
            "/Library/Fonts/Arial.ttf",
        ]
        .map(PathBuf::from),
    );
    for path in &candidates {
        if let Ok(bytes) = std::fs::read(path) {
            // Read once per process; plotters keeps a 'static reference.
            return Ok(Box::leak(bytes.into_boxed_slice()));
        }
    }
    bail!(
        "no TrueType font for the plot labels: install one (Debian: apt install fonts-dejavu-core) \
         or point FETCHRL_FONT at a .ttf"
    )
}

pub fn run(args: PlotArgs) -> Result<()> {
    let curves = args
        .runs
        .iter()
        .map(|p| read_curve(p, args.metric, args.x, args.smooth))
        .collect::<Result<Vec<_>>>()?;
    let font = load_font()?;
    plotters::style::register_font("sans-serif", FontStyle::Normal, font)
        .map_err(|_| anyhow::anyhow!("the font for the plot labels could not be parsed"))?;

    let (mut x_max, mut y_min, mut y_max) = (0f64, f64::INFINITY, f64::NEG_INFINITY);
    for c in &curves {
        for &(x, y) in &c.points {
            x_max = x_max.max(x);
            y_min = y_min.min(y);
            y_max = y_max.max(y);
        }
    }
    if let Metric::SuccessRate = args.metric {
        (y_min, y_max) = (0.0, 1.0);
    } else if y_max - y_min < 1e-9 {
        (y_min, y_max) = (y_min - 1.0, y_max + 1.0);
    }
    let title = args.title.clone().unwrap_or_else(|| {
        let smooth = if args.smooth > 1 {
            format!(" (mean of {} epochs)", args.smooth)
        } else {
            String::new()
        };
        format!("{}{smooth}", args.metric.field())
    });

    let draw = || -> std::result::Result<(), Box<dyn std::error::Error>> {
        let root = SVGBackend::new(&args.out, (900, 540)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(56)
            .build_cartesian_2d(0f64..x_max.max(1.0), y_min..y_max)?;
        chart
            .configure_mesh()
            .x_desc(args.x.label())
            .y_desc(args.metric.field())
            .draw()?;
        for (i, c) in curves.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().copied(),
                    color.stroke_width(2),
                ))?
                .label(c.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", args.out.display()))?;
    println!(
        "{}: {} run(s), {} vs {}",
        args.out.display(),
        curves.len(),
        args.metric.field(),
        args.x.label()
    );
    Ok(())
}
