//! PNG line charts shared by every subcommand: a figure is a vertical stack of panels,
//! each panel a set of named (x, y) series.

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

/// One named curve.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// Points in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Dashed reference curves are drawn thinner.
    pub dashed: bool,
}

impl Series {
    /// A solid curve.
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points, dashed: false }
    }

    /// A thin reference curve (desired trajectory, limits).
    pub fn reference(name: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Self { name: name.into(), points, dashed: true }
    }
}

/// One chart of a figure.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// X axis label (with unit).
    pub x_label: String,
    /// Y axis label (with unit).
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
}

/// Writes `panels` stacked vertically into a PNG of `width` pixels.
pub fn save_png(path: &Path, width: u32, panels: &[Panel]) -> Result<()> {
    let panel_height = 360;
    let height = panel_height * panels.len().max(1) as u32;
    render_png(path, (width, height), |root| {
        for (panel, area) in panels.iter().zip(root.split_evenly((panels.len().max(1), 1)).iter()) {
            draw_panel(panel, area).with_context(|| format!("drawing panel '{}'", panel.title))?;
        }
        Ok(())
    })
}

/// The drawing area every figure is drawn on: an RGB buffer.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// DejaVu Sans (licence: `launcher/assets/LICENSE-DejaVu.txt`), built in so that plotting needs
/// no system font, fontconfig or freetype; it has the Greek letters the labels use.
static SANS_SERIF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Draws a white `size` (width, height) figure with `draw` and writes it to `path` as a PNG.
pub fn render_png(path: &Path, size: (u32, u32), draw: impl FnOnce(&Canvas<'_>) -> Result<()>) -> Result<()> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let registered = *FONT
        .get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, SANS_SERIF).is_ok());
    anyhow::ensure!(registered, "the built-in font launcher/assets/DejaVuSans.ttf does not parse");
    let (width, height) = size;
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
    }
    let write = || -> Result<()> {
        let file = std::io::BufWriter::new(std::fs::File::create(path)?);
        let mut encoder = png::Encoder::new(file, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header()?;
        writer.write_image_data(&rgb)?;
        writer.finish()?;
        Ok(())
    };
    write().with_context(|| format!("writing {}", path.display()))
}

fn draw_panel(panel: &Panel, area: &Canvas<'_>) -> Result<()> {
    let (x_range, y_range) = bounds(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d(x_range, y_range)?;
    chart.configure_mesh().x_desc(&panel.x_label).y_desc(&panel.y_label).draw()?;
    for (i, series) in panel.series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let style = if series.dashed { color.stroke_width(1) } else { color.stroke_width(2) };
        chart
            .draw_series(LineSeries::new(series.points.iter().copied(), style))?
            .label(&series.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    Ok(())
}

/// Axis ranges covering every finite point, padded by 5% so curves do not touch the frame.
fn bounds(panel: &Panel) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let finite =
        panel.series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in finite {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return (0.0..1.0, 0.0..1.0);
    }
    let pad = |lo: f64, hi: f64| {
        let span = if hi - lo > 1e-12 { hi - lo } else { lo.abs().max(1.0) };
        (lo - 0.05 * span)..(hi + 0.05 * span)
    };
    (pad(x0, x1), pad(y0, y1))
}
