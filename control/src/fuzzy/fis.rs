//! MATLAB Fuzzy Logic Toolbox FIS text import (the subset fuzzylite reads).
//!
//! Integral defuzzifiers get fuzzylite's resolution of 100 midpoint samples
//! (MATLAB samples 101 points including the ends, so centroids can differ in
//! the third decimal); we follow fuzzylite, the reference we test against.

use super::defuzz::{Defuzzifier, DEFAULT_RESOLUTION};
use super::engine::{EngineSpec, InputSpec, OutputSpec, RuleBlockSpec, RuleSpec, TermSpec};
use super::ops::{SNorm, TNorm};
use super::term::Term;
use crate::error::{ControlError, Result};

fn perr(line: usize, message: impl Into<String>) -> ControlError {
    ControlError::Parse { line, message: message.into() }
}

fn unquote(s: &str) -> &str {
    s.trim().trim_matches('\'')
}

fn tnorm(line: usize, s: &str) -> Result<TNorm> {
    Ok(match s {
        "min" => TNorm::Minimum,
        "prod" => TNorm::AlgebraicProduct,
        "bounded_difference" => TNorm::BoundedDifference,
        "drastic_product" => TNorm::DrasticProduct,
        "einstein_product" => TNorm::EinsteinProduct,
        "hamacher_product" => TNorm::HamacherProduct,
        "nilpotent_minimum" => TNorm::NilpotentMinimum,
        _ => return Err(perr(line, format!("unknown T-norm method `{s}`"))),
    })
}

fn snorm(line: usize, s: &str) -> Result<SNorm> {
    Ok(match s {
        "max" => SNorm::Maximum,
        "probor" => SNorm::AlgebraicSum,
        "sum" => SNorm::UnboundedSum,
        "bounded_sum" => SNorm::BoundedSum,
        "drastic_sum" => SNorm::DrasticSum,
        "einstein_sum" => SNorm::EinsteinSum,
        "hamacher_sum" => SNorm::HamacherSum,
        "nilpotent_maximum" => SNorm::NilpotentMaximum,
        "normalized_sum" => SNorm::NormalizedSum,
        _ => return Err(perr(line, format!("unknown S-norm method `{s}`"))),
    })
}

fn numbers(line: usize, s: &str) -> Result<Vec<f64>> {
    let inner = s.trim().trim_start_matches('[').trim_end_matches(']');
    inner
        .split(|c: char| c.is_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| super::fll::parse_number(t).ok_or_else(|| perr(line, format!("expected a number, found `{t}`"))))
        .collect()
}

/// `'name':'type',[params]` → a term.
fn membership(line: usize, s: &str) -> Result<TermSpec> {
    let (name, rest) = s.split_once(':').ok_or_else(|| perr(line, "expected 'name':'type',[params]"))?;
    let (kind, params) = rest.split_once(',').ok_or_else(|| perr(line, "expected 'name':'type',[params]"))?;
    let (name, kind, p) = (unquote(name).to_string(), unquote(kind), numbers(line, params)?);
    let need = |n: usize| if p.len() == n { Ok(()) } else { Err(perr(line, format!("{kind} `{name}` takes {n} parameters, got {}", p.len()))) };
    let term = match kind {
        "trimf" => {
            need(3)?;
            Term::Triangle { a: p[0], b: p[1], c: p[2], height: 1.0 }
        }
        "trapmf" => {
            need(4)?;
            Term::Trapezoid { a: p[0], b: p[1], c: p[2], d: p[3], height: 1.0 }
        }
        "gaussmf" => {
            need(2)?;
            Term::Gaussian { mean: p[1], sd: p[0], height: 1.0 }
        }
        "gauss2mf" => {
            need(4)?;
            Term::GaussianProduct { mean_a: p[1], sd_a: p[0], mean_b: p[3], sd_b: p[2], height: 1.0 }
        }
        "gbellmf" => {
            need(3)?;
            Term::Bell { center: p[2], width: p[0], slope: p[1], height: 1.0 }
        }
        "sigmf" => {
            need(2)?;
            Term::Sigmoid { inflection: p[1], slope: p[0], height: 1.0 }
        }
        "dsigmf" => {
            need(4)?;
            Term::SigmoidDifference { left: p[1], rising: p[0], falling: p[2], right: p[3], height: 1.0 }
        }
        "psigmf" => {
            need(4)?;
            Term::SigmoidProduct { left: p[1], rising: p[0], falling: p[2], right: p[3], height: 1.0 }
        }
        "smf" => {
            need(2)?;
            Term::SShape { start: p[0], end: p[1], height: 1.0 }
        }
        "zmf" => {
            need(2)?;
            Term::ZShape { start: p[0], end: p[1], height: 1.0 }
        }
        "pimf" => {
            need(4)?;
            Term::PiShape { bottom_left: p[0], top_left: p[1], top_right: p[2], bottom_right: p[3], height: 1.0 }
        }
        "constant" => {
            need(1)?;
            Term::Constant { value: p[0] }
        }
        "linear" => Term::Linear { coefficients: p },
        _ => return Err(perr(line, format!("unknown membership function `{kind}`"))),
    };
    Ok(TermSpec { name, term })
}

#[derive(Default)]
struct Var {
    name: String,
    range: Option<(f64, f64)>,
    terms: Vec<TermSpec>,
}

/// Parses FIS text into a spec.
pub fn parse(text: &str) -> Result<EngineSpec> {
    let mut system: Vec<(usize, String, String)> = Vec::new();
    let mut inputs: Vec<Var> = Vec::new();
    let mut outputs: Vec<Var> = Vec::new();
    let mut rules: Vec<(usize, String)> = Vec::new();
    #[derive(PartialEq)]
    enum S {
        None,
        System,
        Input,
        Output,
        Rules,
    }
    let mut section = S::None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.split('%').next().unwrap_or("").trim();
        if l.is_empty() {
            continue;
        }
        if l.starts_with('[') && l.ends_with(']') {
            let name = &l[1..l.len() - 1];
            section = if name == "System" {
                S::System
            } else if name.starts_with("Input") {
                inputs.push(Var::default());
                S::Input
            } else if name.starts_with("Output") {
                outputs.push(Var::default());
                S::Output
            } else if name == "Rules" {
                S::Rules
            } else {
                return Err(perr(line, format!("unknown section [{name}]")));
            };
            continue;
        }
        if section == S::Rules {
            rules.push((line, l.to_string()));
            continue;
        }
        let (k, v) = l.split_once('=').ok_or_else(|| perr(line, format!("expected key=value, found `{l}`")))?;
        let (k, v) = (k.trim(), v.trim());
        match section {
            S::None => return Err(perr(line, "expected [System] first")),
            S::System => system.push((line, k.to_string(), v.to_string())),
            S::Input | S::Output => {
                let var = if section == S::Input { inputs.last_mut() } else { outputs.last_mut() }.ok_or_else(|| perr(line, "no variable"))?;
                match k {
                    "Name" => var.name = unquote(v).to_string(),
                    "Range" => {
                        let r = numbers(line, v)?;
                        if r.len() != 2 {
                            return Err(perr(line, "Range takes two numbers"));
                        }
                        var.range = Some((r[0], r[1]));
                    }
                    "NumMFs" => {}
                    _ if k.starts_with("MF") => var.terms.push(membership(line, v)?),
                    _ => return Err(perr(line, format!("unknown key `{k}`"))),
                }
            }
            S::Rules => unreachable!(),
        }
    }
    let get = |key: &str, default: &str| -> (usize, String) {
        system.iter().find(|(_, k, _)| k == key).map(|(l, _, v)| (*l, unquote(v).to_string())).unwrap_or((0, default.to_string()))
    };
    let (_, name) = get("Name", "fis");
    let (tl, kind) = get("Type", "mamdani");
    let sugeno = match kind.as_str() {
        "mamdani" => false,
        "sugeno" => true,
        k => return Err(perr(tl, format!("unknown Type `{k}`"))),
    };
    let (l, and_m) = get("AndMethod", "min");
    let conjunction = tnorm(l, &and_m)?;
    let (l, or_m) = get("OrMethod", "max");
    let disjunction = snorm(l, &or_m)?;
    let (l, imp) = get("ImpMethod", "min");
    let implication = if sugeno { None } else { Some(tnorm(l, &imp)?) };
    let (l, agg) = get("AggMethod", "max");
    let aggregation = if sugeno { None } else { Some(snorm(l, &agg)?) };
    let (l, dm) = get("DefuzzMethod", if sugeno { "wtaver" } else { "centroid" });
    let r = DEFAULT_RESOLUTION;
    let defuzzifier = match dm.as_str() {
        "centroid" => Defuzzifier::Centroid(r),
        "bisector" => Defuzzifier::Bisector(r),
        "mom" => Defuzzifier::MeanOfMaximum(r),
        "som" => Defuzzifier::SmallestOfMaximum(r),
        "lom" => Defuzzifier::LargestOfMaximum(r),
        "wtaver" => Defuzzifier::WeightedAverage,
        "wtsum" => Defuzzifier::WeightedSum,
        d => return Err(perr(l, format!("unknown DefuzzMethod `{d}`"))),
    };
    let range = |v: &Var| v.range.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let mut spec = EngineSpec { name: name.clone(), ..EngineSpec::default() };
    for v in &inputs {
        let (min, max) = range(v);
        spec.inputs.push(InputSpec { name: v.name.clone(), description: String::new(), enabled: true, min, max, lock_range: false, terms: v.terms.clone() });
    }
    for v in &outputs {
        let (min, max) = range(v);
        spec.outputs.push(OutputSpec {
            name: v.name.clone(),
            description: String::new(),
            enabled: true,
            min,
            max,
            lock_range: false,
            aggregation,
            defuzzifier: Some(defuzzifier),
            default_value: f64::NAN,
            lock_previous: false,
            terms: v.terms.clone(),
        });
    }
    let mut block = RuleBlockSpec {
        name: String::new(),
        description: String::new(),
        enabled: true,
        conjunction: Some(conjunction),
        disjunction: Some(disjunction),
        implication,
        rules: vec![],
    };
    for (line, text) in rules {
        block.rules.push(RuleSpec { text: fis_rule(line, &text, &inputs, &outputs)?, line });
    }
    spec.rule_blocks.push(block);
    Ok(spec)
}

/// `1 -2, 1 (0.5) : 1` → `if a is A1 and b is not B2 then y is Y1 with 0.5`.
fn fis_rule(line: usize, text: &str, inputs: &[Var], outputs: &[Var]) -> Result<String> {
    let bad = |m: &str| perr(line, format!("rule `{text}`: {m}"));
    let (lhs, rest) = text.split_once(',').ok_or_else(|| bad("expected `inputs, outputs (weight) : connection`"))?;
    let (outs, conn) = rest.split_once(':').ok_or_else(|| bad("missing `: connection`"))?;
    let (outs, weight) = match outs.split_once('(') {
        Some((o, w)) => (o, w.trim().trim_end_matches(')').trim().parse::<f64>().map_err(|_| bad("bad weight"))?),
        None => (outs, 1.0),
    };
    let join = match conn.trim() {
        "1" => "and",
        "2" => "or",
        c => return Err(bad(&format!("connection must be 1 (and) or 2 (or), found `{c}`"))),
    };
    let index = |s: &str| -> Result<i64> { s.parse::<i64>().map_err(|_| bad(&format!("term index `{s}` must be an integer"))) };
    let props = |idx: Vec<&str>, vars: &[Var], what: &str| -> Result<Vec<String>> {
        if idx.len() != vars.len() {
            return Err(bad(&format!("expected {} {what} indices, found {}", vars.len(), idx.len())));
        }
        let mut v = Vec::new();
        for (k, s) in idx.iter().enumerate() {
            let i = index(s)?;
            if i == 0 {
                continue;
            }
            let term = vars[k].terms.get(i.unsigned_abs() as usize - 1).ok_or_else(|| bad(&format!("{what} {} has no term {}", vars[k].name, i.abs())))?;
            v.push(format!("{} is {}{}", vars[k].name, if i < 0 { "not " } else { "" }, term.name));
        }
        Ok(v)
    };
    let ante = props(lhs.split_whitespace().collect(), inputs, "input")?;
    let cons = props(outs.split_whitespace().collect(), outputs, "output")?;
    if ante.is_empty() || cons.is_empty() {
        return Err(bad("a rule needs at least one input and one output term"));
    }
    let mut s = format!("if {} then {}", ante.join(&format!(" {join} ")), cons.join(" and "));
    if weight != 1.0 {
        s += &format!(" with {weight}");
    }
    Ok(s)
}
