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

/// Draws panels stacked vertically to `path` (.svg or .png), atomically.
pub fn stacked(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    ensure_font()?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    let size = (1000u32, 260 * panels.len() as u32 + 60);
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let tmp = tempfile::Builder::new().prefix(".pendulum-plot-").suffix(&format!(".{ext}")).tempfile_in(dir).with_context(|| format!("cannot write {}", path.display()))?;
    match ext.as_str() {
        "svg" => draw(SVGBackend::new(tmp.path(), size).into_drawing_area(), title, x_label, panels)?,
        "png" => draw(BitMapBackend::new(tmp.path(), size).into_drawing_area(), title, x_label, panels)?,
        _ => bail!("plot {} must end in .svg or .png", path.display()),
    }
    tmp.persist(path).map_err(|e| anyhow!("cannot write {}: {}", path.display(), e.error))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, title: &str, x_label: &str, panels: &[Panel]) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("plot: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let areas = root.split_evenly((panels.len(), 1));
    let (x0, x1) = panels
        .iter()
        .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0)))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(x), b.max(x)));
    let (x0, x1) = if x0.is_finite() && x1 > x0 { (x0, x1) } else { (0.0, 1.0) };
    for (area, panel) in areas.iter().zip(panels) {
        let (mut y0, mut y1) = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|q| q.1))
            .filter(|y| y.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
        if !(y0.is_finite() && y1.is_finite()) {
            (y0, y1) = (-1.0, 1.0);
        }
        let pad = ((y1 - y0) * 0.08).max(1e-9);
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
    }
    root.present().map_err(err)?;
    Ok(())
}

/// θ (true and measured), x and force of a simulation run.
pub fn trajectory(path: &Path, title: &str, samples: &[Sample]) -> Result<()> {
    let pts = |f: &dyn Fn(&Sample) -> f64| samples.iter().map(|s| (s.t_s, f(s))).collect::<Vec<_>>();
    let mut theta = vec![Series { name: "θ true".into(), points: pts(&|s| s.state.theta_rad.to_degrees()) }];
    if samples.iter().any(|s| s.measurement.is_some()) {
        theta.push(Series { name: "θ measured".into(), points: pts(&|s| s.measurement.map_or(f64::NAN, |m| m.theta_rad.to_degrees())) });
    }
    let panels = [
        Panel { y_label: "θ (deg)".into(), series: theta },
        Panel { y_label: "x (m)".into(), series: vec![Series { name: "cart".into(), points: pts(&|s| s.state.x_m) }] },
        Panel { y_label: "force (N)".into(), series: vec![Series { name: "command".into(), points: pts(&|s| s.command.force_n) }] },
    ];
    stacked(path, title, "t (s)", &panels)
}
