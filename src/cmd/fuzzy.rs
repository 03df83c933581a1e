//! `pendulum fuzzy eval|plot|export`.

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::fuzzy::defuzz::sample_x;
use pendulum_control::fuzzy::fll;

use crate::cli::FuzzyCommand;
use crate::io::{csv_f64, read_engine, write_output};
use pendulum_control::error::excerpt;
use crate::plot::{draw_heatmap, draw_panel, render, Figure, Panel, Series};

pub fn run(c: &FuzzyCommand) -> Result<()> {
    match c {
        FuzzyCommand::Eval { engine, inputs, csv } => {
            crate::io::refuse_overwrite(&[("ENGINE", engine.as_path()), ("--inputs", inputs.as_path())], &[("--csv", csv.as_path())])?;
            eval(engine, inputs, csv)
        }
        FuzzyCommand::Plot { engine, output, surface_output } => {
            crate::io::refuse_overwrite(&[("ENGINE", engine.as_path())], &[("-o", output.as_path())])?;
            plot(engine, output, surface_output.as_deref())
        }
        FuzzyCommand::Export { engine, output } => {
            crate::io::refuse_overwrite(&[("ENGINE", engine.as_path())], &[("-o", output.as_path())])?;
            let e = read_engine(engine)?;
            write_output(output, fll::export(e.spec()).as_bytes())
        }
    }
}

fn eval(engine_path: &Path, inputs: &Path, out: &Path) -> Result<()> {
    let mut engine = read_engine(engine_path)?;
    let text = std::fs::read_to_string(inputs).with_context(|| format!("cannot read inputs {}", inputs.display()))?;
    // a spreadsheet's UTF-8 byte-order mark is not part of the first column's name
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().with_context(|| format!("{}: empty file, expected a header row", inputs.display()))?;
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    let names = engine.input_names().iter().map(|s| s.to_string()).collect::<Vec<_>>();
    // position of each engine input among the CSV columns
    let mut index = Vec::with_capacity(names.len());
    for n in &names {
        match cols.iter().position(|c| c == n) {
            Some(i) => index.push(i),
            None => bail!("{}: no column for engine input `{n}` (header has: {})", inputs.display(), excerpt(&cols.join(", "))),
        }
    }
    let mut csv = String::new();
    csv += &cols.join(",");
    for o in engine.output_names() {
        csv += ",";
        csv += o;
    }
    csv.push('\n');
    let (mut rows, mut nan_rows) = (0usize, 0usize);
    let mut x = vec![0.0; names.len()];
    for (ln, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != cols.len() {
            bail!("{}:{}: expected {} values, found {}", inputs.display(), ln + 1, cols.len(), cells.len());
        }
        let values = cells
            .iter()
            .map(|c| fll::parse_number(c).with_context(|| format!("{}:{}: `{}` is not a number", inputs.display(), ln + 1, excerpt(c))))
            .collect::<Result<Vec<f64>>>()?;
        for (k, &i) in index.iter().enumerate() {
            x[k] = values[i];
        }
        let outputs: Vec<f64> = if x.iter().any(|v| v.is_nan()) {
            nan_rows += 1;
            vec![f64::NAN; engine.output_names().len()]
        } else {
            engine.process(&x)?.to_vec()
        };
        let row: Vec<String> = values.iter().chain(outputs.iter()).map(|v| csv_f64(*v)).collect();
        csv += &row.join(",");
        csv.push('\n');
        rows += 1;
    }
    write_output(out, csv.as_bytes())?;
    if nan_rows > 0 {
        tracing::warn!("{nan_rows} of {rows} rows had a NaN input; their outputs are nan");
    }
    Ok(())
}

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

fn plot(engine_path: &Path, out: &Path, surface_output: Option<&str>) -> Result<()> {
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
