//! One evaluation of a 2-input, 15-rule engine: our Mamdani (Centroid 200),
//! our first-order Sugeno, the precomputed surface, and — in the same run —
//! fuzzylite 6.0's own `fuzzylite benchmark` on the same engine files and
//! inputs (Debian package `fuzzylite`; skipped with a note when absent).
use std::hint::black_box;
use std::process::Command;

use criterion::Criterion;
use pendulum_control::fuzzy::{engine_from_fll, surface::Surface};

const MAMDANI: &str = include_str!("engines/mamdani15.fll");
const SUGENO: &str = include_str!("engines/sugeno15.fll");
const INPUTS: usize = 10_000;

/// Deterministic inputs spanning both ranges.
fn inputs() -> Vec<[f64; 2]> {
    let mut state = 7u64;
    let mut rnd = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..INPUTS).map(|_| [-6.0 + 12.0 * rnd(), -27.0 + 54.0 * rnd()]).collect()
}

fn bench(c: &mut Criterion) {
    let xs = inputs();
    for (name, text) in [("mamdani15_centroid200", MAMDANI), ("sugeno15", SUGENO)] {
        let mut engine = engine_from_fll(text).unwrap();
        let mut k = 0;
        c.bench_function(&format!("fuzzy/{name}/ours"), |b| {
            b.iter(|| {
                k = (k + 1) % xs.len();
                black_box(engine.process(black_box(&xs[k])).unwrap()[0])
            })
        });
    }
    let mut engine = engine_from_fll(MAMDANI).unwrap();
    let surface = Surface::build(&mut engine, 0, 97).unwrap();
    println!("surface 97x97 of mamdani15: measured max |error| = {:.4} N", surface.max_error());
    let mut k = 0;
    c.bench_function("fuzzy/mamdani15_centroid200/surface97", |b| {
        b.iter(|| {
            k = (k + 1) % xs.len();
            black_box(surface.eval(black_box(xs[k][0]), black_box(xs[k][1])))
        })
    });
}

/// Runs `fuzzylite benchmark ENGINE INPUTS RUNS` and returns ns per evaluation.
fn fuzzylite(name: &str, text: &str, xs: &[[f64; 2]]) -> Option<f64> {
    let dir = std::env::temp_dir().join(format!("pendulum-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).ok()?;
    let fll = dir.join(format!("{name}.fll"));
    let fld = dir.join("inputs.fld");
    std::fs::write(&fll, text).ok()?;
    let mut data = String::from("angle angular_velocity\n");
    for x in xs {
        data += &format!("{} {}\n", x[0], x[1]);
    }
    std::fs::write(&fld, data).ok()?;
    let out = Command::new("fuzzylite").args(["benchmark", fll.to_str()?, fld.to_str()?, "5"]).output().ok()?;
    std::fs::remove_dir_all(&dir).ok();
    let text = String::from_utf8_lossy(&out.stdout);
    // header row, then a row whose 15th column (after `units`) is sum(t) and 16th mean(t) in ns per run
    let row = text.lines().find(|l| l.starts_with("fuzzylite"))?;
    let cols: Vec<&str> = row.split('\t').collect();
    let mean_ns_per_run: f64 = cols.get(cols.iter().position(|c| *c == "nanoseconds")? + 2)?.parse().ok()?;
    Some(mean_ns_per_run / xs.len() as f64)
}

fn main() {
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c);
    c.final_summary();
    let xs = inputs();
    for (name, text) in [("mamdani15_centroid200", MAMDANI), ("sugeno15", SUGENO)] {
        match fuzzylite(name, text, &xs) {
            Some(ns) => println!("fuzzy/{name}/fuzzylite-6.0: {:.1} ns per evaluation (fuzzylite benchmark, 5 runs of {INPUTS})", ns),
            None => println!("fuzzy/{name}/fuzzylite-6.0: not measured (install the Debian package `fuzzylite`)"),
        }
    }
}
