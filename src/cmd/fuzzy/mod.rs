//! `pendulum fuzzy eval|plot|export`.

mod plot;

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::fuzzy::fll;

use crate::cli::FuzzyCommand;
use crate::io::{csv_f64, read_engine, write_output};
use pendulum_control::error::excerpt;

pub fn run(c: &FuzzyCommand) -> Result<()> {
    match c {
        FuzzyCommand::Eval { engine, inputs, csv } => {
            crate::io::refuse_overwrite(&[("ENGINE", engine.as_path()), ("--inputs", inputs.as_path())], &[("--csv", csv.as_path())])?;
            eval(engine, inputs, csv)
        }
        FuzzyCommand::Plot { engine, output, surface_output } => {
            crate::io::refuse_overwrite(&[("ENGINE", engine.as_path())], &[("-o", output.as_path())])?;
            plot::plot(engine, output, surface_output.as_deref())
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
