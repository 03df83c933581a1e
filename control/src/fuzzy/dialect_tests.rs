//! Unit tests of the fuzzylite/MATLAB/Octave dialect features, with values
//! computed by hand from fuzzylite 6's definitions (the end-to-end parity
//! with the fuzzylite tool itself is in tests/fuzzy_dialects.rs).

use super::fll::valid_name;
use super::term::Term;
use super::{engine_from_fis, engine_from_fll, fis};

fn ts_engine(rule: &str, extra_outputs: &str) -> String {
    format!(
        "Engine: t
InputVariable: x
  range: 0 1
  term: t Ramp 0 1
InputVariable: off
  enabled: false
  range: 0 1
  term: all Triangle 0 0.5 1
OutputVariable: y1
  range: 0 1
  defuzzifier: WeightedSum TakagiSugeno
  term: one Constant 1
  term: one Constant 5
OutputVariable: y2
  range: 0 1
  defuzzifier: WeightedSum TakagiSugeno
  term: one Constant 1
{extra_outputs}RuleBlock:
  conjunction: Minimum
  disjunction: Maximum
  rule: {rule}
"
    )
}

#[test]
fn consequent_hedges_pile_up_on_a_running_degree() {
    // w = 0.36; y1 = very(w) = 0.1296; y2 = somewhat(very(w)) = 0.36, not √0.36
    let mut e = engine_from_fll(&ts_engine("if x is t then y1 is very one and y2 is somewhat one", "")).unwrap();
    let y = e.process(&[0.36, 0.0]).unwrap();
    assert!((y[0] - 0.1296).abs() < 1e-12, "{y:?}; the first `one` (Constant 1) is used");
    assert!((y[1] - 0.36).abs() < 1e-12, "{y:?}");
    // a disabled output's conclusion is skipped with its hedges
    let t = ts_engine("if x is t then y3 is very one and y2 is one", "OutputVariable: y3\n  enabled: false\n  range: 0 1\n  defuzzifier: WeightedSum\n  term: one Constant 1\n");
    let y = engine_from_fll(&t).unwrap().process(&[0.36, 0.0]).unwrap().to_vec();
    assert!(y[2].is_nan() && (y[1] - 0.36).abs() < 1e-12, "{y:?}");
}

#[test]
fn propositions_on_disabled_inputs_are_zero() {
    let mut e = engine_from_fll(&ts_engine("if off is any or x is very t then y1 is one", "")).unwrap();
    assert!((e.process(&[0.5, 0.5]).unwrap()[0] - 0.25).abs() < 1e-12, "`off is any` is 0, not 1");
}

#[test]
fn tsukamoto_inverts_the_monotonic_terms() {
    let t = |class: &str, p: &[f64]| Term::from_parameters(class, p).unwrap();
    let z = |term: &Term, w: f64| term.tsukamoto(w, -1.0, 2.0, &[], &[]);
    assert!((z(&t("Ramp", &[0.2, 0.8]), 0.25) - 0.35).abs() < 1e-12);
    assert!((z(&t("Ramp", &[0.8, 0.2]), 0.25) - 0.65).abs() < 1e-12);
    let s = t("Sigmoid", &[0.5, 10.0]);
    assert!((z(&s, 0.5) - 0.5).abs() < 1e-12);
    assert!((z(&s, 0.2) - (0.5 + (4.0f64).ln() / -10.0)).abs() < 1e-12);
    assert_eq!(z(&s, 1.0), 2.0, "w = 1 gives the range's end the slope points to");
    assert_eq!(z(&t("Sigmoid", &[0.5, -10.0]), 1.0), -1.0);
    // fuzzylite inverts one branch of each S-curve exactly: SShape's first
    // half (w ≤ ½) and ZShape's first half (w ≥ ½); elsewhere its formula
    // is approximate, and we keep it (parity is the point)
    let sh = t("SShape", &[0.0, 1.0]);
    assert!((sh.membership(z(&sh, 0.3), &[]) - 0.3).abs() < 1e-12);
    let zs = t("ZShape", &[0.0, 1.0]);
    assert!((zs.membership(z(&zs, 0.7), &[]) - 0.7).abs() < 1e-12);
    assert!((z(&zs, 0.3) - 0.35f64.sqrt()).abs() < 1e-12, "start + √(−½(w − 1)d²)");
    // Concave: (i − e)/μ(w) + 2e − i, μ taken at w itself (fuzzylite's formula)
    let c = t("Concave", &[0.5, 0.9]);
    assert!((z(&c, 0.3) - ((0.5 - 0.9) / c.membership(0.3, &[]) + 1.8 - 0.5)).abs() < 1e-12);
    // any other term: its membership at w
    assert_eq!(z(&t("Triangle", &[0.0, 0.5, 1.0]), 0.25), 0.5);
}

#[test]
fn binary_term_and_height() {
    let up = Term::from_parameters("Binary", &[0.3, 1.0, 0.8]).unwrap();
    assert_eq!((up.membership(0.2, &[]), up.membership(0.3, &[]), up.membership(0.9, &[])), (0.0, 0.8, 0.8));
    let down = Term::from_parameters("Binary", &[0.3, -1.0]).unwrap();
    assert_eq!((down.membership(0.2, &[]), down.membership(0.4, &[])), (1.0, 0.0));
    assert_eq!(up.parameters(), vec![0.3, 1.0, 0.8]);
}

#[test]
fn names_are_normalised_like_fuzzylite() {
    assert_eq!(valid_name("LDL-Level"), "LDLLevel");
    assert_eq!(valid_name("a.b_c 9"), "a.b_c9");
    assert_eq!(valid_name("  "), "unnamed");
    let e = engine_from_fll("InputVariable: my-in\n  range: 0 1\n  term: lo-w Ramp 1 0\nOutputVariable: o\n  range: 0 1\n  defuzzifier: WeightedAverage\n  term: c Constant 1\nRuleBlock:\n  rule: if myin is low then o is c\n").unwrap();
    assert_eq!(e.input_names(), ["myin"]);
}

const FIS: &str = "\
#Code automatically generated with fuzzylite 6.0.
[System]
Name='codes'
Type='hybrid'
AndMethod='min'
OrMethod='max'
ImpMethod='min'
AggMethod='max'
DefuzzMethod='wtaver'
[Input1]
Name='in-a'
Range=[0.000 1.000]
MF1='A1':'rampmf',[0 1]
MF2='A2':'trimf',[0 0.5 1 0.5]
[Input2]
Name='b'
Range=[0 1]
MF1='B1':'cosinemf',[0.5 1]
[Output1]
Name='y'
Range=[0 1]
Default=0.25
LockPrevious=1
MF1='Y1':'constant',[0.5]
[Rules]
-2.300 1.050 , 1.000 (1.000) : 1
0.990 -1.000 , 1.200 (0.500) : 2
0.000 0.000 , 1.000 (1.000) : 1
1.000 1.010 , 0.000 (1.000) : 1
";

#[test]
fn fis_hedge_codes_become_hedges() {
    let spec = fis::parse(FIS).unwrap();
    let rules: Vec<&str> = spec.rule_blocks[0].rules.iter().map(|r| r.text.as_str()).collect();
    assert_eq!(
        rules,
        ["if ina is not extremely A2 and b is somewhat B1 then y is Y1", "if ina is any or b is not B1 then y is very Y1 with 0.5"],
        "rules with no input or no output term never fire and are left out"
    );
    assert_eq!(spec.outputs[0].default_value, 0.25);
    assert!(spec.outputs[0].lock_previous);
    let super::term::Term::Triangle { height, .. } = spec.inputs[0].terms[1].term else { panic!() };
    assert_eq!(height, 0.5, "a fourth trimf parameter is the height, as in fuzzylite 6");
    for (bad, want) in [("-2.300 1.050", "-2.700 1.050"), ("-2.300 1.050", "-4.000 1.050")] {
        let e = engine_from_fis(&FIS.replace(bad, want)).unwrap_err().to_string();
        assert!(e.starts_with("line 26:") && (e.contains("no hedge") || e.contains("term 4")), "{e}");
    }
}
