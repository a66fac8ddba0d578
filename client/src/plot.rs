//! PNG charts for `stirl compare` (curves) and `stirl reward-report` (scatter).
//!
//! Fonts: plotters' default text backend (`ttf`) finds system fonts through
//! fontconfig, which a server or CI image may not have. We build plotters with
//! the bitmap backend and its `ab_glyph` text backend instead, which draws with a
//! font it is handed as bytes: DejaVu Sans, embedded from the `dejavu` crate
//! (crates.io, fonts under the Bitstream Vera / DejaVu licence). No system
//! library or font file is read at run time.

use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// Size of every chart, in pixels.
pub const WIDTH: u32 = 1024;
pub const HEIGHT: u32 = 640;

/// One line of a line chart, or one point set of a scatter.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// A scatter panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub points: Vec<(f64, f64)>,
}

pub(crate) fn register_font() -> anyhow::Result<()> {
    static LOADED: OnceLock<bool> = OnceLock::new();
    let ok = *LOADED.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular()).is_ok());
    anyhow::ensure!(ok, "the embedded DejaVu Sans font does not load");
    Ok(())
}

/// A padded range covering the finite values (a unit range when there are none).
pub fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let pad = if lo.abs() > 1e-12 { lo.abs() * 0.05 } else { 0.5 };
        return (lo - pad, hi + pad);
    }
    let pad = (hi - lo) * 0.05;
    (lo - pad, hi + pad)
}

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

fn draw_err(path: &Path, e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("drawing {}: {e}", path.display())
}

/// Lines (one per series, with a legend) against a shared x axis.
pub fn line_chart(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[Series]) -> anyhow::Result<()> {
    register_font()?;
    let err = |e: &dyn std::fmt::Display| draw_err(path, e);
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x0, x1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (y0, y1) = range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&|x| format!("{x:.0}"))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let points: Vec<(f64, f64)> = s.points.iter().copied().filter(finite).collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, color.filled()))).map_err(|e| err(&e))?;
    }
    if !series.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Scatter panels side by side, one colour each.
pub fn scatter_panels(path: &Path, panels: &[Panel]) -> anyhow::Result<()> {
    register_font()?;
    let err = |e: &dyn std::fmt::Display| draw_err(path, e);
    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    for (i, (panel, area)) in panels.iter().zip(&areas).enumerate() {
        let (x0, x1) = range(panel.points.iter().map(|p| p.0));
        let (y0, y1) = range(panel.points.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().x_desc(&panel.x_label).y_desc(&panel.y_label).label_style(("sans-serif", 13)).draw().map_err(|e| err(&e))?;
        let color = Palette99::pick(i).to_rgba();
        chart.draw_series(panel.points.iter().copied().filter(finite).map(|p| Circle::new(p, 2, color.mix(0.6).filled()))).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_padded_and_never_empty() {
        assert_eq!(range([0.0, 10.0].into_iter()), (-0.5, 10.5));
        assert_eq!(range([f64::NAN].into_iter()), (0.0, 1.0));
        assert_eq!(range([2.0, 2.0].into_iter()), (1.9, 2.1));
        assert_eq!(range([0.0].into_iter()), (-0.5, 0.5));
    }

    fn png_size(path: &Path) -> (u32, u32) {
        let b = std::fs::read(path).unwrap();
        assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&b[12..16], b"IHDR");
        (u32::from_be_bytes(b[16..20].try_into().unwrap()), u32::from_be_bytes(b[20..24].try_into().unwrap()))
    }

    #[test]
    fn charts_render_text_without_system_fonts() {
        let dir = tempfile::tempdir().unwrap();
        let lines = dir.path().join("lines.png");
        let series = vec![
            Series { label: "a".into(), points: vec![(0.0, 1.0), (1000.0, 2.0), (2000.0, f64::NAN)] },
            Series { label: "b".into(), points: vec![(0.0, 0.5)] },
        ];
        line_chart(&lines, "eval/return by env step", "env steps", "eval/return", &series).unwrap();
        assert_eq!(png_size(&lines), (WIDTH, HEIGHT));
        let scatter = dir.path().join("scatter.png");
        let panel = |t: &str| Panel { title: t.into(), x_label: "true".into(), y_label: "learned".into(), points: vec![(0.0, 1.0), (1.0, 3.0)] };
        scatter_panels(&scatter, &[panel("random"), panel("policy")]).unwrap();
        assert_eq!(png_size(&scatter), (WIDTH, HEIGHT));
        // An empty chart still draws (axes only).
        line_chart(&lines, "empty", "x", "y", &[]).unwrap();
    }
}
