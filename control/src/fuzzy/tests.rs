//! Engine-level conformance tests with hand-computed expected values.

use super::defuzz::Defuzzifier;
use super::engine::*;
use super::ops::{SNorm, TNorm};
use super::surface::Surface;
use super::term::Term;
use super::{engine_from_fis, engine_from_fll, fll};
use crate::ControlError;

const HAND: &str = "\
Engine: hand
InputVariable: x
  enabled: true
  range: 0 1
  lock-range: false
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
OutputVariable: y
  enabled: true
  range: 0 1
  lock-range: false
  aggregation: Maximum
  defuzzifier: Centroid 4
  default: nan
  lock-previous: false
  term: L Rectangle 0 0.5
  term: H Rectangle 0.5 1
RuleBlock: rules
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if x is low then y is L
  rule: if x is high then y is H
";

fn hand_in_code() -> EngineSpec {
    let term = |name: &str, term: Term| TermSpec { name: name.into(), term };
    EngineSpec {
        name: "hand".into(),
        description: String::new(),
        inputs: vec![InputSpec {
            name: "x".into(),
            description: String::new(),
            enabled: true,
            min: 0.0,
            max: 1.0,
            lock_range: false,
            terms: vec![
                term("low", Term::Triangle { a: -1.0, b: 0.0, c: 1.0, height: 1.0 }),
                term("high", Term::Triangle { a: 0.0, b: 1.0, c: 2.0, height: 1.0 }),
            ],
        }],
        outputs: vec![OutputSpec {
            name: "y".into(),
            description: String::new(),
            enabled: true,
            min: 0.0,
            max: 1.0,
            lock_range: false,
            aggregation: Some(SNorm::Maximum),
            defuzzifier: Some(Defuzzifier::Centroid(4)),
            default_value: f64::NAN,
            lock_previous: false,
            terms: vec![
                term("L", Term::Rectangle { start: 0.0, end: 0.5, height: 1.0 }),
                term("H", Term::Rectangle { start: 0.5, end: 1.0, height: 1.0 }),
            ],
        }],
        rule_blocks: vec![RuleBlockSpec {
            name: "rules".into(),
            description: String::new(),
            enabled: true,
            conjunction: Some(TNorm::Minimum),
            disjunction: Some(SNorm::Maximum),
            implication: Some(TNorm::Minimum),
            rules: vec![
                RuleSpec { text: "if x is low then y is L".into(), line: 0 },
                RuleSpec { text: "if x is high then y is H".into(), line: 0 },
            ],
        }],
    }
}

#[test]
fn mamdani_centroid_by_hand() {
    // x = 0.25: low 0.75, high 0.25. Samples 0.125, 0.375 (L, 0.75) and
    // 0.625, 0.875 (H, 0.25): centroid = (0.75·0.5 + 0.25·1.5) / 2 = 0.375.
    let mut e = engine_from_fll(HAND).unwrap();
    assert!((e.process(&[0.25]).unwrap()[0] - 0.375).abs() < 1e-12);
    // x = 0 fires only `low` (high is 0 there): centroid of L = 0.25
    assert!((e.process(&[0.0]).unwrap()[0] - 0.25).abs() < 1e-12);
}

#[test]
fn engine_in_code_and_from_file_behave_identically() {
    let mut a = engine_from_fll(HAND).unwrap();
    let mut b = Engine::new(hand_in_code()).unwrap();
    for k in 0..=200 {
        let x = -0.5 + k as f64 * 0.01;
        let (ya, yb) = (a.process(&[x]).unwrap()[0], b.process(&[x]).unwrap()[0]);
        assert!(ya.to_bits() == yb.to_bits(), "x = {x}: {ya} vs {yb}");
    }
}

#[test]
fn fll_export_round_trips() {
    let spec = fll::parse(super::controllers::FUZZY_PID_FLL).unwrap();
    let text = fll::export(&spec);
    let back = fll::parse(&text).unwrap();
    let strip = |mut s: EngineSpec| {
        for b in &mut s.rule_blocks {
            for r in &mut b.rules {
                r.line = 0;
            }
        }
        s
    };
    assert_eq!(strip(back.clone()), strip(spec.clone()));
    let (mut a, mut b) = (Engine::new(spec).unwrap(), Engine::new(back).unwrap());
    for (e, r) in [(-5.0, 20.0), (0.0, 0.0), (2.5, -3.0)] {
        assert_eq!(a.process(&[e, r]).unwrap(), b.process(&[e, r]).unwrap());
    }
}

const SUGENO: &str = "\
Engine: sugeno
InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
OutputVariable: avg
  range: 0 10
  defuzzifier: WeightedAverage TakagiSugeno
  default: nan
  term: zero Constant 0
  term: ten Constant 10
  term: line Linear 2 1
OutputVariable: sum
  range: 0 10
  defuzzifier: WeightedSum TakagiSugeno
  default: -1
  term: zero Constant 0
  term: ten Constant 10
RuleBlock:
  conjunction: Minimum
  disjunction: Maximum
  rule: if x is low then avg is zero and sum is zero
  rule: if x is high then avg is ten and sum is ten with 0.5
  rule: if x is very high then avg is line
";

#[test]
fn takagi_sugeno_zero_and_first_order_by_hand() {
    let mut e = engine_from_fll(SUGENO).unwrap();
    // x = 0.25: low 0.75; high 0.25 × 0.5 = 0.125; very high 0.0625
    // avg = (0.75·0 + 0.125·10 + 0.0625·(2·0.25 + 1)) / (0.75 + 0.125 + 0.0625)
    let out = e.process(&[0.25]).unwrap().to_vec();
    let want_avg = (1.25 + 0.0625 * 1.5) / 0.9375;
    assert!((out[0] - want_avg).abs() < 1e-12, "{out:?}");
    // sum = 0.75·0 + 0.125·10
    assert!((out[1] - 1.25).abs() < 1e-12);
}

#[test]
fn default_value_when_no_rule_fires_and_nan_inputs() {
    let mut e = engine_from_fll(SUGENO).unwrap();
    // outside both triangles: nothing fires
    let out = e.process(&[5.0]).unwrap().to_vec();
    assert!(out[0].is_nan(), "default nan");
    assert_eq!(out[1], -1.0, "default -1");
    let err = e.process(&[f64::NAN]).unwrap_err().to_string();
    assert!(err.contains("`x` is NaN"), "{err}");
    let locked = SUGENO.replace("  default: -1\n", "  default: -1\n  lock-previous: true\n");
    let mut e = engine_from_fll(&locked).unwrap();
    let first = e.process(&[0.25]).unwrap()[1];
    assert_eq!(e.process(&[5.0]).unwrap()[1], first, "lock-previous keeps the last value");
}

#[test]
fn hedges_parentheses_and_weights_by_hand() {
    let text = "\
Engine: h
InputVariable: a
  range: 0 1
  term: t Triangle 0 0.5 1
InputVariable: b
  range: 0 1
  term: u Ramp 0 1
OutputVariable: y
  range: 0 1
  defuzzifier: WeightedSum
  default: 0
  term: one Constant 1
RuleBlock:
  conjunction: AlgebraicProduct
  disjunction: Maximum
  rule: if (a is very t or b is not u) and b is somewhat u then y is one with 0.5
";
    let mut e = engine_from_fll(text).unwrap();
    // a = 0.4: t = 0.8, very → 0.64; b = 0.36: u = 0.36, not → 0.64, somewhat → 0.6
    // (max(0.64, 0.64)) · 0.6 · weight 0.5 = 0.192; WeightedSum of Constant 1 = 0.192
    assert!((e.process(&[0.4, 0.36]).unwrap()[0] - 0.192).abs() < 1e-12);
}

#[test]
fn errors_name_the_line_and_the_problem() {
    let cases = [
        (HAND.replace("rule: if x is low then y is L", "rule: if x low then y is L"), 24, "expected `is`"),
        (HAND.replace("rule: if x is low then y is L", "rule: if x is medium then y is L"), 24, "unknown term `medium`"),
        (HAND.replace("rule: if x is low then y is L", "rule: if z is low then y is L"), 24, "unknown variable `z`"),
        (HAND.replace("term: low Triangle -1 0 1", "term: low Triangle -1 0"), 6, "a b c"),
        (HAND.replace("term: low Triangle -1 0 1", "term: low Blob 1"), 6, "unknown term `Blob`"),
        (HAND.replace("  lock-range: false\n  term: low", "  lock-rang: false\n  term: low"), 5, "unknown key"),
        (HAND.replace("defuzzifier: Centroid 4", "defuzzifier: Centroid x"), 13, "resolution"),
    ];
    for (text, line, what) in cases {
        match engine_from_fll(&text) {
            Err(ControlError::Parse { line: l, message }) => {
                assert_eq!(l, line, "{message}");
                assert!(message.contains(what), "{message}");
            }
            other => panic!("expected a parse error with `{what}`, got {other:?}"),
        }
    }
    // no conjunction but the rule uses `and`
    let t = HAND.replace("conjunction: Minimum", "conjunction: none").replace("if x is low then", "if x is low and x is high then");
    assert!(engine_from_fll(&t).unwrap_err().to_string().contains("conjunction: none"));
}

#[test]
fn fis_import_matches_the_same_engine_in_fll() {
    let fis = "\
[System]
Name='hand'
Type='mamdani'
NumInputs=1
NumOutputs=1
NumRules=2
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='centroid'

[Input1]
Name='x'
Range=[0 1]
NumMFs=2
MF1='low':'trimf',[-1 0 1]
MF2='high':'trimf',[0 1 2]

[Output1]
Name='y'
Range=[0 1]
NumMFs=2
MF1='L':'trapmf',[0 0 0.5 0.5]
MF2='H':'gaussmf',[0.1 0.75]

[Rules]
1, 1 (1) : 1
2, 2 (0.5) : 1
";
    let mut a = engine_from_fis(fis).unwrap();
    let fll_text = "\
Engine: hand
InputVariable: x
  range: 0 1
  term: low Triangle -1 0 1
  term: high Triangle 0 1 2
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid 100
  default: nan
  term: L Trapezoid 0 0 0.5 0.5
  term: H Gaussian 0.75 0.1
RuleBlock:
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  rule: if x is low then y is L
  rule: if x is high then y is H with 0.5
";
    let mut b = engine_from_fll(fll_text).unwrap();
    for k in 0..=20 {
        let x = k as f64 / 20.0;
        assert_eq!(a.process(&[x]).unwrap()[0].to_bits(), b.process(&[x]).unwrap()[0].to_bits());
    }
    assert!(engine_from_fis(&fis.replace("'trimf',[-1 0 1]", "'trimf',[-1 0]")).unwrap_err().to_string().contains("line 17"));
}

#[test]
fn surface_error_bound_holds_at_random_points() {
    let mut e = engine_from_fll(super::controllers::FUZZY_FLL).unwrap();
    let s = Surface::build(&mut e, 0, 49).unwrap();
    assert!(s.max_error() > 0.0 && s.max_error() < 1.0, "{}", s.max_error());
    // a simple LCG: deterministic points that are not on the check grid
    let mut state = 12345u64;
    let mut rnd = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        let (x, y) = (-6.0 + 12.0 * rnd(), -27.0 + 54.0 * rnd());
        worst = worst.max((e.process(&[x, y]).unwrap()[0] - s.eval(x, y)).abs());
    }
    // the bound is measured on a 6× finer grid, so off-grid points may exceed
    // it slightly; 1.5× covers that without making the check vacuous
    assert!(worst <= 1.5 * s.max_error(), "{worst} vs bound {}", s.max_error());
}

#[test]
fn controller_rejects_mismatched_engines() {
    let e = engine_from_fll(HAND).unwrap();
    let err = super::controllers::FuzzyBalancer::new(e, 20.0, None).unwrap_err().to_string();
    assert!(err.contains("angle, angular_velocity") && err.contains("force"), "{err}");
}
