//! Draws the cost per sample against the number of followers from the CSV that
//! `scripts/bench-scale.sh` writes, for `muv sim` (one process) and `muv run` (lockstep, one
//! process per follower), log-log, and prints a least-squares linear fit of cost vs N for both:
//! slope [µs per follower], intercept [µs], R².
//!
//!     cargo run --release --example plot_scale -- bench-scale.csv docs/figures/bench-scale.png
//!
//! The CSV needs a header with at least the columns `mode` (`sim` or `run`), `followers` and
//! `us_per_sample`; several rows per (mode, N) (repetitions) are reduced to their median, and
//! the fit is made on the medians (a run beside a compiler is an outlier, not a trend).
//! The output format follows the extension (`.png` or `.svg`). Text uses the bundled DejaVu Sans,
//! registered as `src/output/plot.rs` does it, so no system font is needed.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The bundled font (DejaVu Sans, Bitstream Vera licence: `assets/DejaVuSans-LICENSE.txt`).
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family name the bundled font is registered under (the one `src/output/plot.rs` uses).
const FAMILY: &str = "sans-serif";

/// Least-squares line y = a + b·x.
#[derive(Debug, Clone, Copy)]
struct Fit {
    slope: f64,
    intercept: f64,
    r2: f64,
}

fn fit(points: &[(f64, f64)]) -> Option<Fit> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx == 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ss_res: f64 = points.iter().map(|p| (p.1 - intercept - slope * p.0).powi(2)).sum();
    let r2 = if syy > 0.0 { 1.0 - ss_res / syy } else { 1.0 };
    Some(Fit { slope, intercept, r2 })
}

/// Per mode, per N: the median µs per sample over the repetitions.
type Medians = BTreeMap<String, Vec<(f64, f64)>>;

fn read_csv(path: &Path) -> Result<Medians> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
    let header: Vec<&str> = lines.next().context("empty CSV")?.split(',').map(str::trim).collect();
    let col = |name: &str| header.iter().position(|h| *h == name).with_context(|| format!("no column {name:?}"));
    let (c_mode, c_n, c_us) = (col("mode")?, col("followers")?, col("us_per_sample")?);
    let mut raw: BTreeMap<(String, u64), Vec<f64>> = BTreeMap::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize| f.get(c).copied().with_context(|| format!("row {}: too few fields", i + 2));
        let us: f64 = match get(c_us)?.parse() {
            Ok(v) => v,
            Err(_) => continue, // a failed run is recorded as NA
        };
        if !us.is_finite() || us <= 0.0 {
            continue;
        }
        let n: u64 = get(c_n)?.parse().with_context(|| format!("row {}: followers", i + 2))?;
        raw.entry((get(c_mode)?.to_owned(), n)).or_default().push(us);
    }
    let mut out = Medians::new();
    for ((mode, n), mut v) in raw {
        v.sort_by(f64::total_cmp);
        let m = if v.len() % 2 == 1 { v[v.len() / 2] } else { 0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2]) };
        out.entry(mode).or_default().push((n as f64, m));
    }
    if out.is_empty() {
        bail!("{}: no usable rows", path.display());
    }
    Ok(out)
}

fn colour(mode: &str) -> RGBColor {
    match mode {
        "sim" => RGBColor(31, 119, 180),
        "run" => RGBColor(214, 39, 40),
        _ => RGBColor(90, 90, 90),
    }
}

fn label(mode: &str) -> &str {
    match mode {
        "sim" => "muv sim (one process)",
        "run" => "muv run (lockstep, a process per follower)",
        other => other,
    }
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, data: &Medians, fits: &BTreeMap<String, Fit>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let font = |size: u32| (FAMILY, size).into_font().color(&BLACK);
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let all: Vec<(f64, f64)> = data.values().flatten().copied().collect();
    let (xmin, xmax) = all.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (ymin, ymax) = all.iter().fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let mut chart = ChartBuilder::on(root)
        .caption("Cost per sample vs number of followers (dt = 10 ms)", font(26))
        .margin(16)
        .margin_right(30)
        .x_label_area_size(56)
        .y_label_area_size(90)
        .build_cartesian_2d((xmin / 1.3..xmax * 1.3).log_scale(), (ymin / 2.0..ymax * 2.0).log_scale())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("followers N")
        .y_desc("wall time per sample [µs]")
        .x_label_style(font(18))
        .y_label_style(font(18))
        .axis_desc_style(font(20))
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| if *y >= 10.0 { format!("{y:.0}") } else { format!("{y:.1}") })
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;

    // Real-time factors: 1x is the 10 ms sample period; 10x and 500x are the targets of
    // `muv run` and `muv sim` with 64 followers.
    let (x0, x1, y0, y1) = (xmin / 1.3, xmax * 1.3, ymin / 2.0, ymax * 2.0);
    for (us, text) in [(10_000.0, "real time (10 ms per sample)"), (1_000.0, "10x real time"), (20.0, "500x real time")]
    {
        if us > y0 && us < y1 {
            chart
                .draw_series(LineSeries::new([(x0, us), (x1, us)], BLACK.mix(0.35).stroke_width(1)))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            chart
                .draw_series(std::iter::once(Text::new(text.to_owned(), (x1 / 2.1, us * 1.14), font(15))))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    for (mode, pts) in data {
        let c = colour(mode);
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .label(label(mode))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 5, c.filled()))).map_err(|e| anyhow::anyhow!("{e}"))?;
        if let Some(f) = fits.get(mode) {
            // The fitted line, where it is positive (log axes).
            let steps = 60;
            let line: Vec<(f64, f64)> = (0..=steps)
                .map(|i| xmin * (xmax / xmin).powf(i as f64 / steps as f64))
                .map(|x| (x, f.intercept + f.slope * x))
                .filter(|p| p.1 > ymin / 2.0)
                .collect();
            let text = format!("fit {}: {:.1} µs + {:.2} µs·N (R² = {:.3})", mode, f.intercept, f.slope, f.r2);
            chart
                .draw_series(DashedLineSeries::new(line, 6, 4, c.mix(0.7).stroke_width(1)))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(text)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.mix(0.7)));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(font(16))
        .draw()
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (csv, out) = match &args[..] {
        [csv, out] => (Path::new(csv), Path::new(out)),
        [csv] => (Path::new(csv), Path::new("scale.png")),
        _ => bail!("usage: plot_scale <bench-scale.csv> [<figure.png|.svg>]"),
    };
    register_font(FAMILY, FontStyle::Normal, FONT_TTF)
        .map_err(|_| anyhow::anyhow!("assets/DejaVuSans.ttf: the bundled font could not be loaded"))?;
    let data = read_csv(csv)?;

    let mut fits = BTreeMap::new();
    println!("{:<5} {:>4} {:>14} {:>18}", "mode", "N", "µs/sample", "µs/sample/follower");
    for (mode, pts) in &data {
        for &(n, us) in pts {
            println!("{mode:<5} {n:>4.0} {us:>14.1} {:>18.2}", us / n);
        }
    }
    for (mode, pts) in &data {
        if let Some(f) = fit(pts) {
            println!(
                "least-squares fit, {mode}: cost per sample = {:.2} µs + {:.3} µs/follower × N, R² = {:.4} ({} points)",
                f.intercept,
                f.slope,
                f.r2,
                pts.len()
            );
            fits.insert(mode.clone(), f);
        }
    }

    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    let size = (1100, 750);
    match out.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw(&SVGBackend::new(out, size).into_drawing_area(), &data, &fits)?,
        _ => draw(&BitMapBackend::new(out, size).into_drawing_area(), &data, &fits)?,
    }
    println!("figure: {}", out.display());
    Ok(())
}
