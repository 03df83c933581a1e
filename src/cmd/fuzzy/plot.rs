//! `fuzzy plot`: each variable's terms, and the output's surface over two
//! inputs.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::fuzzy::defuzz::sample_x;

use crate::io::read_engine;
use crate::plot::{draw_heatmap, draw_panel, render, Figure, Panel, Series};

struct EngineFigure {
    panels: Vec<(String, Panel)>,
    surface: Option<Surface>,
}

struct Surface {
    caption: String,
    x: (f64, f64, String),
    y: (f64, f64, String),
    z: Vec<Vec<f64>>,
}

impl Figure for EngineFigure {
    fn size(&self) -> (u32, u32) {
        (1000, 220 * self.panels.len() as u32 + if self.surface.is_some() { 620 } else { 0 })
    }
    fn draw<DB: plotters::prelude::DrawingBackend>(&self, root: &plotters::prelude::DrawingArea<DB, plotters::coord::Shift>) -> Result<()> {
        let (top, bottom) = match &self.surface {
            Some(_) => {
                let h = 220 * self.panels.len() as u32;
                root.split_vertically(h)
            }
            None => (root.clone(), root.clone()),
        };
        for (area, (label, panel)) in top.split_evenly((self.panels.len(), 1)).iter().zip(&self.panels) {
            draw_panel(area, label, panel, None)?;
        }
        if let Some(s) = &self.surface {
            draw_heatmap(&bottom, &s.caption, (s.x.0, s.x.1, &s.x.2), (s.y.0, s.y.1, &s.y.2), &s.z)?;
        }
        Ok(())
    }
}

/// Range to draw a variable over: its own, or its terms' extent when infinite.
fn draw_range(min: f64, max: f64) -> (f64, f64) {
    let lo = if min.is_finite() { min } else { -1.0 };
    let hi = if max.is_finite() { max } else { lo + 2.0 };
    (lo, hi)
}

pub(super) fn plot(engine_path: &Path, out: &Path, surface_output: Option<&str>) -> Result<()> {
    let mut engine = read_engine(engine_path)?;
    let spec = engine.spec().clone();
    let mut panels = Vec::new();
    let vars = spec.inputs.iter().map(|v| (&v.name, v.min, v.max, &v.terms)).chain(spec.outputs.iter().map(|v| (&v.name, v.min, v.max, &v.terms)));
    for (name, min, max, terms) in vars {
        let (lo, hi) = draw_range(min, max);
        let series = terms
            .iter()
            // terms that read the engine's variables have no curve of x alone
            .filter(|t| match &t.term {
                pendulum_control::fuzzy::term::Term::Function(f) => f.variables().next().is_none(),
                term => !term.is_dynamic(),
            })
            .map(|t| Series { name: t.name.clone(), points: sample_x(lo, hi, 400).map(|x| (x, t.term.membership(x, &[]))).collect() })
            .collect();
        panels.push((name.clone(), Panel { y_label: "membership".into(), series }));
    }
    let surface = if spec.inputs.len() == 2 {
        let k = match surface_output {
            None => 0,
            Some(n) => spec.outputs.iter().position(|o| o.name == n).with_context(|| format!("no output `{n}` in the engine"))?,
        };
        let (xr, yr) = (draw_range(spec.inputs[0].min, spec.inputs[0].max), draw_range(spec.inputs[1].min, spec.inputs[1].max));
        let n = 80;
        let mut z = vec![vec![f64::NAN; n]; n];
        for (j, y) in sample_x(yr.0, yr.1, n).enumerate() {
            for (i, x) in sample_x(xr.0, xr.1, n).enumerate() {
                z[j][i] = engine.process(&[x, y])?[k];
            }
        }
        Some(Surface {
            caption: format!("{} ({}, {})", spec.outputs[k].name, spec.inputs[0].name, spec.inputs[1].name),
            x: (xr.0, xr.1, spec.inputs[0].name.clone()),
            y: (yr.0, yr.1, spec.inputs[1].name.clone()),
            z,
        })
    } else {
        if surface_output.is_some() {
            bail!("--surface-output needs a 2-input engine");
        }
        None
    };
    render(out, &EngineFigure { panels, surface })
}
