//! PNG charts shared by every subcommand: a figure is a vertical stack of panels, each panel a
//! set of named (x, y) series ([`save_png`]) or of curves on log axes ([`save_log_png`]).

use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Why a figure was not drawn or written; every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The built-in font does not parse (a broken build).
    #[error("the built-in font record/assets/DejaVuSans.ttf does not parse")]
    Font,
    /// Plotters refused to draw a panel or the canvas.
    #[error("drawing {what} of {path}: {detail}")]
    Draw {
        /// The PNG file.
        path: PathBuf,
        /// What was being drawn: `panel '<title>'`, `the canvas`.
        what: String,
        /// What plotters said.
        detail: String,
    },
    /// The PNG file could not be created or written.
    #[error("writing {path}: {source}")]
    Io {
        /// The PNG file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The PNG encoder failed.
    #[error("writing {path}: {source}")]
    Encode {
        /// The PNG file.
        path: PathBuf,
        /// The encoder's error.
        source: png::EncodingError,
    },
}

impl PlotError {
    /// Drawing `what` into `path` failed with `detail`.
    pub fn draw(path: &Path, what: impl Into<String>, detail: impl Display) -> Self {
        Self::Draw { path: path.to_path_buf(), what: what.into(), detail: detail.to_string() }
    }
}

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
pub fn save_png(path: &Path, width: u32, panels: &[Panel]) -> Result<(), PlotError> {
    let panel_height = 360;
    let height = panel_height * panels.len().max(1) as u32;
    render_png(path, (width, height), |root| {
        for (panel, area) in panels.iter().zip(root.split_evenly((panels.len().max(1), 1)).iter()) {
            draw_panel(panel, area)
                .map_err(|e| PlotError::draw(path, format!("panel '{}'", panel.title), e))?;
        }
        Ok(())
    })
}

/// The drawing area every figure is drawn on: an RGB buffer.
pub type Canvas<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// DejaVu Sans (licence: `record/assets/LICENSE-DejaVu.txt`), built in so that plotting needs
/// no system font, fontconfig or freetype; it has the Greek letters the labels use.
static SANS_SERIF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Draws a white `size` (width, height) figure with `draw` and writes it to `path` as a PNG.
///
/// `draw`'s errors name `path` ([`PlotError::draw`]).
pub fn render_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Canvas<'_>) -> Result<(), PlotError>,
) -> Result<(), PlotError> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let registered = *FONT
        .get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, SANS_SERIF).is_ok());
    if !registered {
        return Err(PlotError::Font);
    }
    let (width, height) = size;
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let canvas = |e| PlotError::draw(path, "the canvas", e);
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(canvas)?;
        draw(&root)?;
        root.present().map_err(canvas)?;
    }
    let io = |source| PlotError::Io { path: path.to_path_buf(), source };
    let encode = |source| PlotError::Encode { path: path.to_path_buf(), source };
    let file = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut encoder = png::Encoder::new(file, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(encode)?;
    writer.write_image_data(&rgb).map_err(encode)?;
    writer.finish().map_err(encode)
}

fn draw_panel<'a>(panel: &Panel, area: &Canvas<'a>) -> Result<(), Box<dyn std::error::Error + 'a>> {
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

/// A curve on a log-y chart.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Legend text.
    pub name: String,
    /// Points.
    pub points: Vec<(f64, f64)>,
    /// Draw dots instead of a line (time series).
    pub dots: bool,
}

/// One panel with a log y axis (and a log x axis when `log_x`).
#[derive(Debug, Clone)]
pub struct LogPanel {
    /// Title.
    pub title: String,
    /// X label.
    pub x_label: String,
    /// Y label.
    pub y_label: String,
    /// Log x axis.
    pub log_x: bool,
    /// Curves.
    pub curves: Vec<Curve>,
}

fn range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (1.0, 10.0);
    }
    if log {
        (lo / 1.3, hi * 1.3)
    } else {
        let pad = ((hi - lo) * 0.03).max(1e-9);
        (lo - pad, hi + pad)
    }
}

macro_rules! draw_curves {
    ($chart:expr, $panel:expr) => {{
        let chart = &mut $chart;
        chart.configure_mesh().x_desc(&$panel.x_label).y_desc(&$panel.y_label).draw()?;
        for (i, c) in $panel.curves.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts = c.points.iter().copied().filter(|(x, y)| *y > 0.0 && (!$panel.log_x || *x > 0.0));
            if c.dots {
                chart
                    .draw_series(pts.map(|p| Circle::new(p, 1, color.filled())))?
                    .label(&c.name)
                    .legend(move |(x, y)| Circle::new((x + 9, y), 3, color.filled()));
            } else {
                chart
                    .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
                    .label(&c.name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            }
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }};
}

fn draw_log_panel<'a>(panel: &LogPanel, area: &Canvas<'a>) -> Result<(), Box<dyn std::error::Error + 'a>> {
    let (x0, x1) = range(panel.curves.iter().flat_map(|c| c.points.iter().map(|p| p.0)), panel.log_x);
    let (y0, y1) = range(panel.curves.iter().flat_map(|c| c.points.iter().map(|p| p.1)), true);
    let mut builder = ChartBuilder::on(area);
    builder.caption(&panel.title, ("sans-serif", 18)).margin(12).x_label_area_size(40).y_label_area_size(70);
    if panel.log_x {
        let mut chart = builder.build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
        draw_curves!(chart, panel);
    } else {
        let mut chart = builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale())?;
        draw_curves!(chart, panel);
    }
    Ok(())
}

/// Writes `panels` stacked vertically into a PNG.
pub fn save_log_png(path: &Path, width: u32, panels: &[LogPanel]) -> Result<(), PlotError> {
    render_png(path, (width, 380 * panels.len().max(1) as u32), |root| {
        for (panel, area) in panels.iter().zip(root.split_evenly((panels.len().max(1), 1)).iter()) {
            draw_log_panel(panel, area)
                .map_err(|e| PlotError::draw(path, format!("panel '{}'", panel.title), e))?;
        }
        Ok(())
    })
}
