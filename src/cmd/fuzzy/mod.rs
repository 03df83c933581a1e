//! `pendulum fuzzy eval|plot|export`.

mod plot;

use std::path::Path;

use anyhow::{bail, Context, Result};
use pendulum_control::fuzzy::fll;

use crate::cli::FuzzyCommand;
use crate::io::{read_engine, write_output};
use crate::rows::{CsvFile, CsvWriter};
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
    // through the csv crate: a spreadsheet's byte-order mark and quotes are understood
    let mut file = CsvFile::open(inputs)?;
    let cols = file.columns.clone();
    let names = engine.input_names().iter().map(|s| s.to_string()).collect::<Vec<_>>();
    // position of each engine input among the CSV columns
    let mut index = Vec::with_capacity(names.len());
    for n in &names {
        match cols.iter().position(|c| c == n) {
            Some(i) => index.push(i),
            None => bail!("{}: no column for engine input `{n}` (header has: {})", inputs.display(), excerpt(&cols.join(", "))),
        }
    }
    let mut csv = CsvWriter::with_columns(Vec::new(), cols.iter().map(String::as_str).chain(engine.output_names().iter().map(|s| s.as_ref())))?;
    let (mut rows, mut nan_rows) = (0usize, 0usize);
    let mut x = vec![0.0; names.len()];
    for record in file.records() {
        let (ln, cells) = record?;
        let values = cells
            .iter()
            .map(|c| fll::parse_number(c).with_context(|| format!("{}:{ln}: `{}` is not a number", inputs.display(), excerpt(c))))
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
        csv.record(values.iter().chain(outputs.iter()).copied())?;
        rows += 1;
    }
    write_output(out, &csv.finish()?)?;
    if nan_rows > 0 {
        tracing::warn!("{nan_rows} of {rows} rows had a NaN input; their outputs are nan");
    }
    Ok(())
}
