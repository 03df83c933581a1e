//! End-to-end: `pendulum fuzzy eval` against the reference implementation,
//! fuzzylite 6.0's own command-line tool (Debian package `fuzzylite`, installed
//! by the Makefile), on engines that exercise every term, norm, hedge and
//! defuzzifier, at inputs that include exact vertices and shoulders.
//!
//! Tolerance: fuzzylite prints 12 decimals here, so values agree to 1e-11
//! when both compute the same formulas; 1e-9 leaves room for the last
//! printed digit's rounding after a centroid's sum of 1000 products.
mod common;
use common::*;
use std::path::Path;
use std::process::Command;

const TOLERANCE: f64 = 1e-9;
const TNORMS: [&str; 7] = ["Minimum", "AlgebraicProduct", "BoundedDifference", "DrasticProduct", "EinsteinProduct", "HamacherProduct", "NilpotentMinimum"];
const SNORMS: [&str; 9] = ["Maximum", "AlgebraicSum", "BoundedSum", "DrasticSum", "EinsteinSum", "HamacherSum", "NilpotentMaximum", "NormalizedSum", "UnboundedSum"];
const INTEGRAL: [&str; 5] = ["Centroid", "Bisector", "SmallestOfMaximum", "LargestOfMaximum", "MeanOfMaximum"];

/// Every shape with a term in `a`; each is used by one rule. (No term may be
/// called `cos` or another function name: fuzzylite reads those as hedges.)
const A_TERMS: [&str; 17] = [
    "tri Triangle 0 0.3 0.6",
    "trap Trapezoid 0.2 0.4 0.6 0.9",
    "rect Rectangle 0.45 0.7",
    "gauss Gaussian 0.5 0.15",
    "gprod GaussianProduct 0.3 0.1 0.6 0.1",
    "bell Bell 0.5 0.2 2",
    "sig Sigmoid 0.5 12",
    "sdiff SigmoidDifference 0.25 20 20 0.75",
    "sprod SigmoidProduct 0.25 20 -20 0.75",
    "ramp Ramp 0.1 0.9",
    "sshape SShape 0.1 0.8",
    "zshape ZShape 0.2 0.9",
    "pi PiShape 0.1 0.4 0.6 0.9",
    "cosine Cosine 0.5 0.6",
    "spike Spike 0.5 0.5",
    "concave Concave 0.6 0.9",
    "disc Discrete 0 0 0.3 1 0.7 0.4 1 0",
];
const Y_TERMS: [&str; 6] = [
    "t1 Triangle 0 0.2 0.4",
    "t2 Trapezoid 0.1 0.3 0.5 0.7 0.8",
    "t3 Gaussian 0.6 0.1",
    "t4 Bell 0.8 0.1 3 0.9",
    "t5 Cosine 0.4 0.5",
    "t6 PiShape 0.5 0.7 0.8 1.0",
];
const HEDGES: [&str; 6] = ["", "very ", "somewhat ", "not ", "extremely ", "seldom "];

fn mamdani(i: usize, conj: &str, disj: &str, imp: &str, agg: &str, defuzz: &str, res: usize) -> String {
    let mut s = format!("Engine: conformance{i}\nInputVariable: a\n  enabled: true\n  range: 0 1\n  lock-range: false\n");
    for t in A_TERMS {
        s += &format!("  term: {t}\n");
    }
    s += "InputVariable: b\n  enabled: true\n  range: 0 1\n  lock-range: false\n  term: lo Ramp 1 0\n  term: mid Triangle 0 0.5 1\n  term: hi Ramp 0 1\n";
    s += &format!("OutputVariable: y\n  enabled: true\n  range: 0 1\n  lock-range: false\n  aggregation: {agg}\n  defuzzifier: {defuzz} {res}\n  default: nan\n  lock-previous: false\n");
    for t in Y_TERMS {
        s += &format!("  term: {t}\n");
    }
    s += &format!("RuleBlock: rules\n  enabled: true\n  conjunction: {conj}\n  disjunction: {disj}\n  implication: {imp}\n  activation: General\n");
    let b_terms = ["lo", "mid", "hi"];
    for (k, t) in A_TERMS.iter().enumerate() {
        let name = t.split_whitespace().next().unwrap();
        let hedge = HEDGES[(k + i) % HEDGES.len()];
        let join = if k % 3 == 0 { "or" } else { "and" };
        let out = Y_TERMS[(k + i) % Y_TERMS.len()].split_whitespace().next().unwrap();
        let weight = if k % 4 == 1 { " with 0.7" } else { "" };
        let b = b_terms[(k + 2 * i) % 3];
        if k % 5 == 2 {
            s += &format!("  rule: if (a is {hedge}{name} or b is not {b}) and b is any then y is {out}{weight}\n");
        } else {
            s += &format!("  rule: if a is {hedge}{name} {join} b is {b} then y is {out}{weight}\n");
        }
    }
    s
}

fn sugeno(defuzz: &str, conj: &str) -> String {
    let mut s = String::from("Engine: sugeno\nInputVariable: a\n  enabled: true\n  range: 0 1\n  lock-range: false\n");
    for t in &A_TERMS[..6] {
        s += &format!("  term: {t}\n");
    }
    s += "InputVariable: b\n  enabled: true\n  range: 0 1\n  lock-range: false\n  term: lo Ramp 1 0\n  term: hi Ramp 0 1\n";
    s += &format!("OutputVariable: y\n  enabled: true\n  range: -10 10\n  lock-range: false\n  aggregation: none\n  defuzzifier: {defuzz} TakagiSugeno\n  default: nan\n  lock-previous: false\n");
    s += "  term: c1 Constant -3\n  term: c2 Constant 2.5\n  term: l1 Linear 2 -1\n  term: l2 Linear -1.5 0.5 4\n";
    s += &format!("RuleBlock: rules\n  enabled: true\n  conjunction: {conj}\n  disjunction: Maximum\n  implication: none\n  activation: General\n");
    let outs = ["c1", "c2", "l1", "l2"];
    for (k, t) in A_TERMS[..6].iter().enumerate() {
        let name = t.split_whitespace().next().unwrap();
        let b = if k % 2 == 0 { "lo" } else { "hi" };
        s += &format!("  rule: if a is {name} and b is {b} then y is {}\n", outs[k % 4]);
    }
    s
}

/// The input grid: 0.05 steps over [-0.1, 1.1] for a (hitting 0.3, 0.45, 0.6, …
/// exactly as decimal text) times 5 values of b.
fn grid() -> Vec<(f64, f64)> {
    let mut v = Vec::new();
    for i in 0..=24 {
        for b in ["0", "0.25", "0.5", "0.8", "1"] {
            let a: f64 = format!("{:.2}", -0.1 + 0.05 * i as f64).parse().unwrap();
            v.push((a, b.parse().unwrap()));
        }
    }
    v
}

fn fuzzylite_outputs(dir: &Path, engine: &Path, inputs: &[(f64, f64)]) -> Vec<f64> {
    let fld = dir.join("in.fld");
    let mut text = String::from("a b\n");
    for (a, b) in inputs {
        text += &format!("{a} {b}\n");
    }
    std::fs::write(&fld, text).unwrap();
    let out = dir.join("out.fld");
    let status = Command::new("fuzzylite")
        .args(["-i", engine.to_str().unwrap(), "-of", "fld", "-d", fld.to_str().unwrap(), "-o", out.to_str().unwrap(), "-decimals", "12", "-dheader", "false", "-dinputs", "false"])
        .status()
        .expect("the `fuzzylite` reference tool is missing: run `make test`, which installs the Debian package");
    assert!(status.success());
    std::fs::read_to_string(out).unwrap().lines().map(|l| l.trim().parse::<f64>().unwrap_or(f64::NAN)).collect()
}

fn ours(dir: &Path, engine: &Path, inputs: &[(f64, f64)]) -> Vec<f64> {
    let csv = dir.join("in.csv");
    let mut text = String::from("b,a\n");
    for (a, b) in inputs {
        text += &format!("{b},{a}\n");
    }
    std::fs::write(&csv, text).unwrap();
    let out = dir.join("out.csv");
    ok(&["fuzzy", "eval", engine.to_str().unwrap(), "--inputs", csv.to_str().unwrap(), "--csv", out.to_str().unwrap()]);
    let text = std::fs::read_to_string(out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("b,a,y"), "input columns as given, then outputs");
    lines.map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap()).collect()
}

fn compare(name: &str, fll: &str) {
    let dir = tempfile::tempdir().unwrap();
    let engine = dir.path().join(format!("{name}.fll"));
    std::fs::write(&engine, fll).unwrap();
    let inputs = grid();
    let want = fuzzylite_outputs(dir.path(), &engine, &inputs);
    let got = ours(dir.path(), &engine, &inputs);
    assert_eq!(want.len(), got.len());
    for ((w, g), (a, b)) in want.iter().zip(&got).zip(&inputs) {
        let same = (w.is_nan() && g.is_nan()) || (w - g).abs() <= TOLERANCE;
        assert!(same, "{name} at a={a} b={b}: fuzzylite {w}, ours {g}\n{fll}");
    }
}

#[test]
fn mamdani_engines_match_fuzzylite() {
    // 63 engines (lcm of 7 and 9): every T-norm as conjunction and as
    // implication with every S-norm as disjunction and as aggregation, and
    // every integral defuzzifier at several resolutions
    for i in 0..63 {
        let fll = mamdani(i, TNORMS[i % 7], SNORMS[i % 9], TNORMS[(i + 3) % 7], SNORMS[(i + 5) % 9], INTEGRAL[i % 5], 100 + 37 * i);
        compare(&format!("mamdani{i}"), &fll);
    }
}

#[test]
fn takagi_sugeno_engines_match_fuzzylite() {
    for (d, c) in [("WeightedAverage", "Minimum"), ("WeightedSum", "AlgebraicProduct"), ("WeightedAverage", "HamacherProduct")] {
        compare(&format!("sugeno-{d}"), &sugeno(d, c));
    }
}

#[test]
fn shipped_controller_engines_match_fuzzylite() {
    let dir = tempfile::tempdir().unwrap();
    for (file, names) in [("control/engines/fuzzy.fll", ("angle", "angular_velocity")), ("control/engines/fuzzy-pid.fll", ("error", "error_rate"))] {
        let engine = Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        let mut fld = format!("{} {}\n", names.0, names.1);
        let mut csv = format!("{},{}\n", names.0, names.1);
        for i in 0..=24 {
            for j in 0..=12 {
                let (a, w) = (-7.5 + 0.625 * i as f64, -30.0 + 5.0 * j as f64);
                fld += &format!("{a} {w}\n");
                csv += &format!("{a},{w}\n");
            }
        }
        std::fs::write(dir.path().join("in.fld"), &fld).unwrap();
        std::fs::write(dir.path().join("in.csv"), &csv).unwrap();
        let out = dir.path().join("ref.fld");
        let st = Command::new("fuzzylite")
            .args(["-i", engine.to_str().unwrap(), "-of", "fld", "-d", dir.path().join("in.fld").to_str().unwrap(), "-o", out.to_str().unwrap(), "-decimals", "12", "-dheader", "false", "-dinputs", "false"])
            .status()
            .expect("fuzzylite reference tool");
        assert!(st.success());
        let ours_csv = dir.path().join("ours.csv");
        ok(&["fuzzy", "eval", engine.to_str().unwrap(), "--inputs", dir.path().join("in.csv").to_str().unwrap(), "--csv", ours_csv.to_str().unwrap()]);
        let reference: Vec<Vec<f64>> = std::fs::read_to_string(out).unwrap().lines().map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect()).collect();
        let mine: Vec<Vec<f64>> = std::fs::read_to_string(ours_csv).unwrap().lines().skip(1).map(|l| l.split(',').skip(2).map(|v| v.parse().unwrap()).collect()).collect();
        assert_eq!(reference.len(), mine.len());
        for (r, m) in reference.iter().zip(&mine) {
            for (a, b) in r.iter().zip(m) {
                assert!((a - b).abs() <= TOLERANCE, "{file}: fuzzylite {r:?} ours {m:?}");
            }
        }
    }
}

#[test]
fn eval_bad_input_and_nan_rows() {
    let dir = tempfile::tempdir().unwrap();
    let engine = Path::new(env!("CARGO_MANIFEST_DIR")).join("control/engines/fuzzy.fll");
    let e = engine.to_str().unwrap();
    let csv = dir.path().join("in.csv");
    let out = dir.path().join("out.csv");
    std::fs::write(&csv, "angle,speed\n1,2\n").unwrap();
    assert!(fails(&["fuzzy", "eval", e, "--inputs", csv.to_str().unwrap(), "--csv", out.to_str().unwrap()]).contains("angular_velocity"));
    std::fs::write(&csv, "angle,angular_velocity\n1,x\n").unwrap();
    assert!(fails(&["fuzzy", "eval", e, "--inputs", csv.to_str().unwrap(), "--csv", out.to_str().unwrap()]).contains(":2"));
    assert!(!out.exists(), "no partial output");
    std::fs::write(&csv, "angle,angular_velocity\n1,nan\n0,0\n").unwrap();
    let run = pendulum(&["fuzzy", "eval", e, "--inputs", csv.to_str().unwrap(), "--csv", out.to_str().unwrap()]);
    assert!(run.status.success());
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().nth(1), Some("1,nan,nan"), "NaN in, nan out");
    // the warning about it, written to a pipe, carries no terminal colour codes
    let log = String::from_utf8_lossy(&run.stderr);
    assert!(log.contains("NaN input"), "{log}");
    assert!(!log.contains('\u{1b}'), "ANSI escapes in a log that is not a terminal: {log:?}");
    let bad = dir.path().join("bad.fll");
    std::fs::write(&bad, std::fs::read_to_string(&engine).unwrap().replace("then force is N4", "then force is N9")).unwrap();
    let msg = fails(&["fuzzy", "eval", bad.to_str().unwrap(), "--inputs", csv.to_str().unwrap(), "--csv", out.to_str().unwrap()]);
    assert!(msg.contains("line ") && msg.contains("N9"), "{msg}");
    // the sim verb checks an engine's signals at load time
    let msg = fails(&["sim", "--controller", "fuzzy", "--engine", Path::new(env!("CARGO_MANIFEST_DIR")).join("control/engines/fuzzy-pid.fll").to_str().unwrap()]);
    assert!(msg.contains("expects inputs [angle, angular_velocity]"), "{msg}");
}

#[test]
fn plot_and_export() {
    let dir = tempfile::tempdir().unwrap();
    let engine = Path::new(env!("CARGO_MANIFEST_DIR")).join("control/engines/fuzzy-pid.fll");
    let svg = dir.path().join("e.svg");
    ok(&["fuzzy", "plot", engine.to_str().unwrap(), "-o", svg.to_str().unwrap()]);
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("error_rate") && text.contains("<rect"), "terms and a surface heat map");
    let fll = dir.path().join("e.fll");
    ok(&["fuzzy", "export", engine.to_str().unwrap(), "-o", fll.to_str().unwrap()]);
    let csv = dir.path().join("in.csv");
    std::fs::write(&csv, "error,error_rate\n1.5,-3\n-4,20\n").unwrap();
    let (o1, o2) = (dir.path().join("o1.csv"), dir.path().join("o2.csv"));
    ok(&["fuzzy", "eval", engine.to_str().unwrap(), "--inputs", csv.to_str().unwrap(), "--csv", o1.to_str().unwrap()]);
    ok(&["fuzzy", "eval", fll.to_str().unwrap(), "--inputs", csv.to_str().unwrap(), "--csv", o2.to_str().unwrap()]);
    assert_eq!(std::fs::read_to_string(o1).unwrap(), std::fs::read_to_string(o2).unwrap(), "exported FLL evaluates identically");
}
