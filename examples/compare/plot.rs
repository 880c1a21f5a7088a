//! `--plot DIR`: the paper's Graphs 1-4, speedup and utilisation against threads, one figure
//! per scene (two panels), one line per strategy, as SVG and PNG.
//!
//! Owns drawing only; the numbers are the records the tables print.

use crate::Record;
use plotters::prelude::*;
use std::path::Path;

/// Registers a TrueType font from the system for the labels (plotters draws text with
/// ab_glyph and ships no font). Returns where it came from.
pub fn load_font() -> Result<String, String> {
    let candidates = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        "/System/Library/Fonts/Supplemental/Arial.ttf",
        "C:\\Windows\\Fonts\\arial.ttf",
    ];
    for path in candidates {
        if let Ok(bytes) = std::fs::read(path) {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                return Ok(path.to_owned());
            }
        }
    }
    Err(format!(
        "no TrueType font found for the plot labels (looked for {candidates:?})"
    ))
}

const COLOURS: [RGBColor; 10] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(213, 94, 0),
    RGBColor(0, 114, 178),
    RGBColor(204, 0, 0),
    RGBColor(204, 121, 167),
    RGBColor(120, 120, 120),
    RGBColor(148, 103, 189),
];

/// Draws the figure of `scene` from `records` (its rows) onto `root`.
fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    scene: &str,
    records: &[&Record],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("plot {scene}: {e}");
    root.fill(&WHITE).map_err(err)?;
    let max_n = records.iter().map(|r| r.threads).max().unwrap_or(1).max(2) as f64;
    let max_s = records
        .iter()
        .map(|r| r.speedup)
        .fold(max_n, f64::max)
        .ceil();
    let mut strategies: Vec<&str> = Vec::new();
    for r in records {
        if !strategies.contains(&r.strategy.as_str()) {
            strategies.push(&r.strategy);
        }
    }
    let panels = root.split_evenly((1, 2));
    for (panel, (label, ideal, top)) in panels.iter().zip([
        ("speedup S = t1 / tn", true, max_s),
        ("utilisation PU = S / n", false, 1.1),
    ]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{scene}: {label}"), ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(44)
            .build_cartesian_2d(0.8f64..max_n + 0.2, 0.0f64..top)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("threads n")
            .x_labels(max_n as usize + 1)
            .x_label_formatter(&|x| {
                if (x - x.round()).abs() < 1e-6 {
                    format!("{x:.0}")
                } else {
                    String::new()
                }
            })
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(err)?;
        let reference: Vec<(f64, f64)> = (1..=max_n as usize)
            .map(|n| (n as f64, if ideal { n as f64 } else { 1.0 }))
            .collect();
        chart
            .draw_series(LineSeries::new(reference, BLACK.mix(0.25).stroke_width(1)))
            .map_err(err)?
            .label("ideal")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK.mix(0.25)));
        for (i, s) in strategies.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            let mut points: Vec<(f64, f64)> = records
                .iter()
                .filter(|r| r.strategy == *s)
                .map(|r| {
                    let y = if ideal { r.speedup } else { r.utilisation };
                    (r.threads as f64, y)
                })
                .collect();
            points.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))
                .map_err(err)?
                .label(*s)
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 16, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(
                    points
                        .into_iter()
                        .map(|p| Circle::new(p, 3, colour.filled())),
                )
                .map_err(err)?;
        }
        if ideal {
            continue;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .label_font(("sans-serif", 12))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Writes `DIR/SCENE.svg` and `DIR/SCENE.png` for every scene of `records`.
pub fn write(dir: &Path, records: &[Record]) -> Result<Vec<String>, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut scenes: Vec<&str> = Vec::new();
    for r in records {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    let mut written = Vec::new();
    for scene in scenes {
        let rows: Vec<&Record> = records.iter().filter(|r| r.scene == scene).collect();
        let svg = dir.join(format!("{scene}.svg"));
        draw(
            SVGBackend::new(&svg, (1100, 420)).into_drawing_area(),
            scene,
            &rows,
        )?;
        let png = dir.join(format!("{scene}.png"));
        draw(
            BitMapBackend::new(&png, (1100, 420)).into_drawing_area(),
            scene,
            &rows,
        )?;
        written.push(svg.display().to_string());
        written.push(png.display().to_string());
    }
    Ok(written)
}
