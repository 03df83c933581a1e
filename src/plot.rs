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

/// Panels stacked vertically, sharing a title and one time (x) range.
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
        // one x range for all: panels read against each other at a glance
        let x = bounds(self.panels.iter().flat_map(|p| p.series.iter()).flat_map(|s| s.points.iter().map(|q| q.0)));
        for (area, panel) in root.split_evenly((self.panels.len(), 1)).iter().zip(self.panels) {
            draw_panel(area, self.x_label, panel, Some(x))?;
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
    pendulum_outputs::set_public(tmp.path())?;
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

/// One line panel over `x_range`, or over its own series' x range. A NaN
/// y breaks the line (a gap in the data is drawn as a gap). Returns the
/// plotting area's pixel columns and rows (absolute, on the backend).
pub fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, x_label: &str, panel: &Panel, x_range: Option<(f64, f64)>) -> Result<(std::ops::Range<i32>, std::ops::Range<i32>)> {
    let (x0, x1) = x_range.unwrap_or_else(|| bounds(panel.series.iter().flat_map(|s| s.points.iter().map(|q| q.0))));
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
        let pieces = line_pieces(&s.points, |p| chart.backend_coord(p));
        chart
            .draw_series(pieces.into_iter().map(|piece| PathElement::new(piece, color.stroke_width(2))))
            .map_err(err)?
            .label(s.name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    if panel.series.len() > 1 {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    }
    Ok(chart.plotting_area().get_pixel_range())
}

/// Turns sharper than this (the cosine between a segment and the next),
/// in pixels, end a piece of line. plotters' bitmap backend draws a thick
/// line as one polygon with mitred joins, and at a near-reversal (a trace
/// that chatters up and down) the mitre point runs off far outside the
/// panel: a reversal sharper than 120° starts a new piece instead, where
/// the mitre is at most twice the half-width. SVG renderers join lines
/// themselves, but get the same pieces (a few more elements).
const SHARPEST_JOIN_COS: f64 = -0.5;

/// A series as the pieces of line to draw: broken at NaN values (gaps) and
/// at reversals sharper than [`SHARPEST_JOIN_COS`] in pixel space.
fn line_pieces(points: &[(f64, f64)], to_px: impl Fn(&(f64, f64)) -> (i32, i32)) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut piece: Vec<(f64, f64)> = Vec::new();
    let mut px: Vec<(f64, f64)> = Vec::new();
    for p in points {
        if !(p.0.is_finite() && p.1.is_finite()) {
            if piece.len() > 1 {
                out.push(std::mem::take(&mut piece));
            }
            piece.clear();
            px.clear();
            continue;
        }
        let q = to_px(p);
        let q = (q.0 as f64, q.1 as f64);
        if px.last() == Some(&q) {
            continue; // same pixel: no direction
        }
        if let [.., a, b] = px.as_slice() {
            let (u, v) = ((b.0 - a.0, b.1 - a.1), (q.0 - b.0, q.1 - b.1));
            let cos = (u.0 * v.0 + u.1 * v.1) / ((u.0 * u.0 + u.1 * u.1).sqrt() * (v.0 * v.0 + v.1 * v.1).sqrt());
            if cos < SHARPEST_JOIN_COS {
                let last = *piece.last().expect("a piece with two pixels has points");
                out.push(std::mem::replace(&mut piece, vec![last]));
                px = vec![*b];
            }
        }
        piece.push(*p);
        px.push(q);
    }
    if piece.len() > 1 {
        out.push(piece);
    }
    out
}

/// Width of a heat map's colour bar with its labels, px.
const COLOUR_BAR_PX: u32 = 110;

/// A heat map of `z[j][i]` over x (columns) and y (rows), with a colour
/// bar on its right labelled with the values (and the range in the caption).
pub fn draw_heatmap<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, caption: &str, x: (f64, f64, &str), y: (f64, f64, &str), z: &[Vec<f64>]) -> Result<()> {
    let (lo, hi) = bounds(z.iter().flatten().copied());
    let (w, _) = area.dim_in_pixel();
    let (map_area, bar_area) = area.split_horizontally(w.saturating_sub(COLOUR_BAR_PX));
    let mut chart = ChartBuilder::on(&map_area)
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
    // the colour bar: the ramp from lo to hi, its values on the right axis;
    // the same top and bottom margins as the map so that both line up
    let mut bar = ChartBuilder::on(&bar_area)
        .margin_top(8 + 18 + 10)
        .margin_bottom(8)
        .margin_left(8)
        .margin_right(4)
        .x_label_area_size(32)
        .right_y_label_area_size(62)
        .build_cartesian_2d(0.0..1.0, lo..hi)
        .map_err(err)?;
    bar.configure_mesh().disable_mesh().disable_x_axis().y_labels(8).y_label_style(("sans-serif", 13)).y_label_formatter(&|v| format!("{}", (v * 1e4).round() / 1e4)).draw().map_err(err)?;
    let steps = 128;
    bar.draw_series((0..steps).map(|k| {
        let (a, b) = (lo + (hi - lo) * k as f64 / steps as f64, lo + (hi - lo) * (k + 1) as f64 / steps as f64);
        Rectangle::new([(0.0, a), (1.0, b)], viridis((k as f64 + 0.5) / steps as f64).filled())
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A force that chatters between the limits at every sample (what a
    /// controller on a quantised sensor does), drawn into a PNG-sized
    /// bitmap: no pixel of the trace may fall outside the plotting area,
    /// but for the half stroke width (1 px) where the first and last
    /// samples sit on its edges. Before the line was cut at reversals, the
    /// mitres of this trace drew 8989 pixels across the title and labels.
    #[test]
    fn a_dense_chattering_trace_stays_inside_its_panel_in_a_bitmap() {
        ensure_font().unwrap();
        let points: Vec<(f64, f64)> = (0..20_000).map(|i| (i as f64 * 1e-3, if (i / 3) % 2 == 0 { 20.0 } else { -20.0 } * (1.0 + 0.001 * (i % 7) as f64))).collect();
        let panels = [Panel { y_label: "force (N)".into(), series: vec![Series { name: "command".into(), points }] }];
        let fig = Stacked { title: "chatter", x_label: "t (s)", panels: &panels };
        let (w, h) = fig.size();
        let mut buf = vec![255u8; (w * h * 3) as usize];
        let (cols, rows);
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let root = root.titled("chatter", ("sans-serif", 22)).unwrap();
            let r = draw_panel(&root, "t (s)", &panels[0], None).unwrap();
            (cols, rows) = r;
            root.present().unwrap();
        }
        let c = COLORS[0];
        let mut outside = 0;
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                let i = ((y as u32 * w + x as u32) * 3) as usize;
                if (buf[i], buf[i + 1], buf[i + 2]) == (c.0, c.1, c.2) && !((cols.start - 1..cols.end + 1).contains(&x) && (rows.start - 1..rows.end + 1).contains(&y)) {
                    outside += 1;
                }
            }
        }
        assert!(rows.len() > 100 && cols.len() > 500, "{cols:?} {rows:?}");
        assert_eq!(outside, 0, "trace pixels outside the plotting area {cols:?} × {rows:?}");
    }

    #[test]
    fn lines_break_at_gaps_and_at_reversals() {
        let px = |p: &(f64, f64)| ((p.0 * 10.0) as i32, (p.1 * 10.0) as i32);
        let pts = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, f64::NAN), (4.0, 1.0), (5.0, 1.0), (6.0, f64::NAN), (7.0, 2.0)];
        // a lone point between gaps draws nothing; no piece spans a NaN
        assert_eq!(line_pieces(&pts, px), vec![vec![(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], vec![(4.0, 1.0), (5.0, 1.0)]]);
        // up and straight back down: two pieces sharing the turning point
        let spike = [(0.0, 0.0), (0.1, 5.0), (0.2, 0.0), (0.3, -1.0)];
        assert_eq!(line_pieces(&spike, px), vec![vec![(0.0, 0.0), (0.1, 5.0)], vec![(0.1, 5.0), (0.2, 0.0), (0.3, -1.0)]]);
    }
}
