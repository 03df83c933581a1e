//! Plots (SVG or PNG, by extension) drawn with plotters.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, bail, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use pendulum_control::sim::Sample;

/// DejaVu Sans from Debian's `fonts-dejavu-core` (installed by the Makefile).
const FONT_PATHS: [&str; 2] = ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/dejavu/DejaVuSans.ttf"];

fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let bytes = FONT_PATHS
            .iter()
            .find_map(|p| std::fs::read(p).ok())
            .ok_or_else(|| format!("no font for plots: install fonts-dejavu-core ({})", FONT_PATHS[0]))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).map_err(|_| "invalid font file".to_string())
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// One named line.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// One panel of a stacked plot: a y label and its lines, sharing the x axis.
pub struct Panel {
    pub y_label: String,
    pub series: Vec<Series>,
}

const COLORS: [RGBColor; 5] = [RGBColor(31, 119, 180), RGBColor(214, 39, 40), RGBColor(44, 160, 44), RGBColor(148, 103, 189), RGBColor(255, 127, 14)];

/// Something that can draw itself on any plotters backend.
pub trait Figure {
    /// Canvas size, px.
    fn size(&self) -> (u32, u32);
    /// Draws on a white canvas.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Panels stacked vertically, sharing a title.
pub struct Stacked<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub panels: &'a [Panel],
}

impl Figure for Stacked<'_> {
    fn size(&self) -> (u32, u32) {
        (1000, 260 * self.panels.len() as u32 + 60)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let root = root.titled(self.title, ("sans-serif", 22)).map_err(err)?;
        for (area, panel) in root.split_evenly((self.panels.len(), 1)).iter().zip(self.panels) {
            draw_panel(area, self.x_label, panel)?;
        }
        Ok(())
    }
}

/// Draws panels stacked vertically to `path` (.svg or .png), atomically.
pub fn stacked(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    render(path, &Stacked { title, x_label, panels })
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("plot: {e:?}")
}

/// Renders with the backend the extension names, to a temporary renamed into place.
pub fn render<F: Figure>(path: &Path, fig: &F) -> Result<()> {
    ensure_font()?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext != "svg" && ext != "png" {
        bail!("plot {} must end in .svg or .png", path.display());
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp = tempfile::Builder::new().prefix(".pendulum-plot-").suffix(&format!(".{ext}")).tempfile_in(dir).with_context(|| format!("cannot write {}", path.display()))?;
    if ext == "svg" {
        let root = SVGBackend::new(tmp.path(), fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        fig.draw(&root)?;
        root.present().map_err(err)?;
    } else {
        let root = BitMapBackend::new(tmp.path(), fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        fig.draw(&root)?;
        root.present().map_err(err)?;
    }
    pendulum_datasets::output::set_public(tmp.path())?;
    tmp.persist(path).map_err(|e| anyhow!("cannot write {}: {}", path.display(), e.error))?;
    Ok(())
}

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (-1.0, 1.0)
    }
}

/// One line panel; its x range covers its own series.
pub fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, x_label: &str, panel: &Panel) -> Result<()> {
    let (x0, x1) = bounds(panel.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)));
    let (y0, y1) = bounds(panel.series.iter().flat_map(|s| s.points.iter().map(|q| q.1)));
    let pad = (y1 - y0) * 0.08;
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(err)?;
    chart.configure_mesh().x_desc(x_label).y_desc(panel.y_label.as_str()).light_line_style(RGBColor(235, 235, 235)).draw().map_err(err)?;
    for (i, s) in panel.series.iter().enumerate() {
        let color = COLORS[i % COLORS.len()];
        chart
            .draw_series(LineSeries::new(s.points.iter().copied().filter(|p| p.1.is_finite()), color.stroke_width(2)))
            .map_err(err)?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    if panel.series.len() > 1 {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    }
    Ok(())
}

/// A heat map of `z[j][i]` over x (columns) and y (rows), with the value range in the caption.
pub fn draw_heatmap<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, caption: &str, x: (f64, f64, &str), y: (f64, f64, &str), z: &[Vec<f64>]) -> Result<()> {
    let (lo, hi) = bounds(z.iter().flatten().copied());
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .caption(format!("{caption}  [{lo:.3} … {hi:.3}]"), ("sans-serif", 18))
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(err)?;
    chart.configure_mesh().x_desc(x.2).y_desc(y.2).disable_mesh().draw().map_err(err)?;
    let (ny, nx) = (z.len(), z.first().map_or(0, Vec::len));
    let (dx, dy) = ((x.1 - x.0) / nx.max(1) as f64, (y.1 - y.0) / ny.max(1) as f64);
    chart
        .draw_series(z.iter().enumerate().flat_map(|(j, row)| {
            row.iter().enumerate().map(move |(i, &v)| {
                let t = if v.is_finite() { (v - lo) / (hi - lo) } else { f64::NAN };
                let color = if t.is_nan() { RGBColor(200, 200, 200) } else { viridis(t) };
                let (x0, y0) = (x.0 + i as f64 * dx, y.0 + j as f64 * dy);
                Rectangle::new([(x0, y0), (x0 + dx, y0 + dy)], color.filled())
            })
        }))
        .map_err(err)?;
    Ok(())
}

/// A compact viridis-like ramp for t in [0, 1].
fn viridis(t: f64) -> RGBColor {
    let stops = [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let f = t.clamp(0.0, 1.0) * (stops.len() - 1) as f64;
    let i = (f as usize).min(stops.len() - 2);
    let u = f - i as f64;
    let mix = |a: f64, b: f64| (a + (b - a) * u) as u8;
    RGBColor(mix(stops[i].0, stops[i + 1].0), mix(stops[i].1, stops[i + 1].1), mix(stops[i].2, stops[i + 1].2))
}

/// θ (readings, the controller's estimate, and the truth drawn last, on
/// top), x and force of a simulation run.
pub fn trajectory(path: &Path, title: &str, samples: &[Sample]) -> Result<()> {
    let pts = |f: &dyn Fn(&Sample) -> f64| samples.iter().map(|s| (s.t_s, f(s))).collect::<Vec<_>>();
    let mut theta = Vec::new();
    if samples.iter().any(|s| s.reading.is_some()) {
        let readings = samples.iter().filter_map(|s| s.reading).map(|(t, th)| (t, th.to_degrees())).collect();
        theta.push(Series { name: "θ readings".into(), points: readings });
    }
    if samples.iter().any(|s| s.estimate.is_some()) {
        theta.push(Series { name: "θ estimate".into(), points: pts(&|s| s.estimate.map_or(f64::NAN, |e| e.state.theta_rad.to_degrees())) });
    }
    theta.push(Series { name: "θ true".into(), points: pts(&|s| s.state.theta_rad.to_degrees()) });
    let panels = [
        Panel { y_label: "θ (deg)".into(), series: theta },
        Panel { y_label: "x (m)".into(), series: vec![Series { name: "cart".into(), points: pts(&|s| s.state.x_m) }] },
        Panel { y_label: "force (N)".into(), series: vec![Series { name: "command".into(), points: pts(&|s| s.command.force_n) }] },
    ];
    stacked(path, title, "t (s)", &panels)
}
