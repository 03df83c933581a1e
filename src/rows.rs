//! Every CSV the binary writes or reads, as serde rows through the `csv`
//! crate (interfaces.md §4): a header row, then one row per record. Numbers
//! are written as [`csv_f64`] gives them (shortest round trip, `nan`), so
//! the files read back exactly. Reading goes through the same crate, so a
//! spreadsheet's quoted fields and its byte-order mark are understood.

use std::io::Write;
use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize, Serializer};

use crate::io::csv_f64;

/// Serialises a float as [`csv_f64`] writes it.
fn number<S: Serializer>(v: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(&csv_f64(*v))
}

/// A row of `sim --csv`: one per control step.
#[derive(Debug, Serialize)]
pub struct TrajectoryRow {
    #[serde(serialize_with = "number")]
    pub t: f64,
    #[serde(serialize_with = "number")]
    pub theta: f64,
    #[serde(serialize_with = "number")]
    pub omega: f64,
    #[serde(serialize_with = "number")]
    pub x: f64,
    #[serde(serialize_with = "number")]
    pub v: f64,
    #[serde(serialize_with = "number")]
    pub force: f64,
}

/// A row of `track --csv`: one per input frame.
#[derive(Debug, Serialize)]
pub struct TrackRow {
    pub frame: u64,
    #[serde(serialize_with = "number")]
    pub t: f64,
    #[serde(serialize_with = "number")]
    pub theta: f64,
    #[serde(serialize_with = "number")]
    pub omega: f64,
    #[serde(serialize_with = "number")]
    pub x: f64,
    pub valid: u8,
    #[serde(serialize_with = "number")]
    pub theta_std: f64,
    #[serde(serialize_with = "number")]
    pub rms_px: f64,
    pub tags: usize,
    pub full_frame: u8,
}

/// A row of `live --csv`: one per frame handled.
#[derive(Debug, Serialize)]
pub struct LiveRow {
    pub source_frame: u64,
    #[serde(serialize_with = "number")]
    pub t: f64,
    #[serde(serialize_with = "number")]
    pub theta: f64,
    #[serde(serialize_with = "number")]
    pub omega: f64,
    #[serde(serialize_with = "number")]
    pub x: f64,
    pub valid: u8,
    #[serde(serialize_with = "number")]
    pub force: f64,
    #[serde(serialize_with = "number")]
    pub latency_ms: f64,
}

/// A row of a dataset's `gt.csv`: one per frame, in order.
#[derive(Debug, Serialize, Deserialize)]
pub struct TruthRow {
    pub frame: u64,
    #[serde(serialize_with = "number")]
    pub t: f64,
    #[serde(serialize_with = "number")]
    pub theta: f64,
    #[serde(serialize_with = "number")]
    pub omega: f64,
    #[serde(serialize_with = "number")]
    pub x: f64,
    pub visible: u8,
}

/// The header row each row type writes (the fields' names, in order).
pub trait Header {
    /// The columns.
    const COLUMNS: &'static [&'static str];
}

impl Header for TrajectoryRow {
    const COLUMNS: &'static [&'static str] = &["t", "theta", "omega", "x", "v", "force"];
}
impl Header for TrackRow {
    const COLUMNS: &'static [&'static str] = &["frame", "t", "theta", "omega", "x", "valid", "theta_std", "rms_px", "tags", "full_frame"];
}
impl Header for LiveRow {
    const COLUMNS: &'static [&'static str] = &["source_frame", "t", "theta", "omega", "x", "valid", "force", "latency_ms"];
}
impl Header for TruthRow {
    const COLUMNS: &'static [&'static str] = &["frame", "t", "theta", "omega", "x", "visible"];
}

/// A CSV being written: its header first, even with no rows.
pub struct CsvWriter<W: Write> {
    w: csv::Writer<W>,
}

impl<W: Write> CsvWriter<W> {
    /// Starts a CSV of `R` rows on `out`.
    pub fn new<R: Header>(out: W) -> Result<Self> {
        Self::with_columns(out, R::COLUMNS)
    }

    /// Starts a CSV with the given header (rows then go in as
    /// [`Self::record`]).
    pub fn with_columns<S: AsRef<[u8]>>(out: W, columns: impl IntoIterator<Item = S>) -> Result<Self> {
        let mut w = csv::WriterBuilder::new().has_headers(false).from_writer(out);
        w.write_record(columns)?;
        Ok(Self { w })
    }

    /// One row.
    pub fn row<R: Serialize + Header>(&mut self, row: &R) -> Result<()> {
        Ok(self.w.serialize(row)?)
    }

    /// One row of numbers, each as [`csv_f64`] writes it.
    pub fn record(&mut self, values: impl IntoIterator<Item = f64>) -> Result<()> {
        Ok(self.w.write_record(values.into_iter().map(csv_f64))?)
    }

    /// Flushes and hands the output back.
    pub fn finish(self) -> Result<W> {
        self.w.into_inner().map_err(|e| anyhow::anyhow!("{}", e.error()))
    }
}

/// The bytes of a CSV of `rows`.
pub fn to_bytes<R: Serialize + Header>(rows: impl IntoIterator<Item = R>) -> Result<Vec<u8>> {
    let mut w = CsvWriter::new::<R>(Vec::new())?;
    for r in rows {
        w.row(&r)?;
    }
    w.finish()
}

/// A CSV file read whole: its header and its records, with a UTF-8
/// byte-order mark left out and blank lines skipped. Every error names the
/// file (and the line).
pub struct CsvFile {
    path: std::path::PathBuf,
    /// The header's column names, trimmed.
    pub columns: Vec<String>,
    reader: csv::Reader<std::io::Cursor<Vec<u8>>>,
}

impl CsvFile {
    /// Opens `path`; fails when it is empty.
    pub fn open(path: &Path) -> Result<Self> {
        let mut bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        if bytes.starts_with(b"\xEF\xBB\xBF") {
            bytes.drain(..3);
        }
        let mut reader = csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(true).from_reader(std::io::Cursor::new(bytes));
        let columns: Vec<String> = reader.headers().map_err(|e| error(path, e))?.iter().map(str::to_string).collect();
        if columns.iter().all(String::is_empty) {
            bail!("{}: empty file, expected a header row", path.display());
        }
        Ok(Self { path: path.to_path_buf(), columns, reader })
    }

    /// Fails unless the header is exactly `R`'s.
    pub fn expect<R: Header>(&self) -> Result<()> {
        if self.columns != R::COLUMNS {
            bail!("{}: the header must be {}", self.path.display(), R::COLUMNS.join(","));
        }
        Ok(())
    }

    /// Each record as its line number and its fields, with as many fields
    /// as the header (or an error naming the line).
    pub fn records(&mut self) -> impl Iterator<Item = Result<(u64, csv::StringRecord)>> + '_ {
        let (path, n) = (self.path.clone(), self.columns.len());
        self.reader.records().filter_map(move |r| match r {
            Err(e) => Some(Err(error(&path, e))),
            Ok(r) if r.iter().all(str::is_empty) => None,
            Ok(r) => {
                let line = r.position().map_or(0, csv::Position::line);
                if r.len() != n {
                    return Some(Err(anyhow::anyhow!("{}:{line}: expected {n} values, found {}", path.display(), r.len())));
                }
                Some(Ok((line, r)))
            }
        })
    }

    /// Each record as an `R` (the header checked first).
    pub fn rows<R: Header + for<'de> Deserialize<'de>>(&mut self) -> Result<Vec<R>> {
        self.expect::<R>()?;
        let path = self.path.clone();
        let header = csv::StringRecord::from(self.columns.clone());
        self.records()
            .map(|r| {
                let (line, record) = r?;
                record.deserialize(Some(&header)).map_err(|e| match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => {
                        let column = err.field().map_or(String::new(), |f| format!(" column {}", f + 1));
                        anyhow::anyhow!("{}:{line}:{column}: {}", path.display(), err.kind())
                    }
                    _ => error(&path, e),
                })
            })
            .collect()
    }
}

/// A csv error, naming the file and the line.
fn error(path: &Path, e: csv::Error) -> anyhow::Error {
    match e.position() {
        Some(p) => anyhow::anyhow!("{}:{}: {}", path.display(), p.line(), e),
        None => anyhow::anyhow!("{}: {e}", path.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each row type's header is its fields' names, as serde sees them.
    fn serde_header<R: Serialize + Header>(row: R) -> String {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(&row).unwrap();
        String::from_utf8(w.into_inner().unwrap()).unwrap().lines().next().unwrap().to_string()
    }

    #[test]
    fn every_header_is_its_row_s_fields() {
        let nan = f64::NAN;
        assert_eq!(serde_header(TrajectoryRow { t: 0.0, theta: 0.0, omega: 0.0, x: 0.0, v: 0.0, force: 0.0 }), TrajectoryRow::COLUMNS.join(","));
        assert_eq!(serde_header(TrackRow { frame: 0, t: 0.0, theta: 0.0, omega: 0.0, x: 0.0, valid: 0, theta_std: nan, rms_px: nan, tags: 0, full_frame: 0 }), TrackRow::COLUMNS.join(","));
        assert_eq!(serde_header(LiveRow { source_frame: 0, t: 0.0, theta: 0.0, omega: 0.0, x: 0.0, valid: 0, force: 0.0, latency_ms: 0.0 }), LiveRow::COLUMNS.join(","));
        assert_eq!(serde_header(TruthRow { frame: 0, t: 0.0, theta: 0.0, omega: 0.0, x: 0.0, visible: 1 }), TruthRow::COLUMNS.join(","));
    }

    #[test]
    fn rows_are_written_as_before_and_read_back_exactly() {
        let rows = [TruthRow { frame: 0, t: 0.1, theta: -1.25e-7, omega: f64::NAN, x: 12345.678, visible: 1 }];
        let bytes = to_bytes(rows).unwrap();
        assert_eq!(String::from_utf8(bytes.clone()).unwrap(), "frame,t,theta,omega,x,visible\n0,0.1,-1.25e-7,nan,12345.678,1\n");
        let empty = to_bytes(Vec::<TruthRow>::new()).unwrap();
        assert_eq!(String::from_utf8(empty).unwrap(), "frame,t,theta,omega,x,visible\n", "the header even with no rows");
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gt.csv");
        // a spreadsheet's byte-order mark, quotes and blank lines
        std::fs::write(&p, b"\xEF\xBB\xBF\"frame\",t,theta,omega,x,visible\n0,0.1,-1.25e-7,nan,12345.678,1\n\n").unwrap();
        let back: Vec<TruthRow> = CsvFile::open(&p).unwrap().rows().unwrap();
        assert_eq!((back.len(), back[0].theta, back[0].x, back[0].visible), (1, -1.25e-7, 12345.678, 1));
        assert!(back[0].omega.is_nan());
    }

    #[test]
    fn bad_files_name_themselves_and_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gt.csv");
        for (text, want) in [
            ("", "empty file"),
            ("frame,t\n", "the header must be frame,t,theta,omega,x,visible"),
            ("frame,t,theta,omega,x,visible\n0,0.1,0,0,0,1\n1,x,0,0,0,1\n", "gt.csv:3: column 2"),
            ("frame,t,theta,omega,x,visible\n0,0.1,0,0\n", "gt.csv:2: expected 6 values, found 4"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = CsvFile::open(&p).and_then(|mut f| f.rows::<TruthRow>().map(|_| ())).unwrap_err().to_string();
            assert!(e.contains(want) && !e.contains('\n'), "{text:?}: {e}");
        }
    }
}
