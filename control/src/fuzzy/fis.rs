//! MATLAB Fuzzy Logic Toolbox FIS text import, read the way fuzzylite 6's
//! `FisImporter` reads it, so a `.fis` file means here what it means to the
//! fuzzylite tool (the reference we test against):
//!
//! - `#` and `//` start a comment anywhere on a line, `%` at its start;
//!   quotes are dropped; spaces around `=`, `:` and `,` are free (Octave).
//! - Variable and term names are normalised as fuzzylite does: only ASCII
//!   letters, digits, `_` and `.` are kept (`LDL-Level` → `LDLLevel`), so
//!   CSV columns use the normalised names.
//! - `[System]` keys: `Name`, `Type` (`mamdani`, `sugeno`, and what
//!   fuzzylite 6 writes: `tsukamoto`, `inverse tsukamoto`, `hybrid`,
//!   `unknown`; fuzzylite reads any value and ignores it, we refuse others
//!   as a likely typo; only `DefuzzMethod` picks the defuzzifier of every output),
//!   `Version`, `Num*`, and the five methods. Variables: `Name`, `Range`,
//!   `NumMFs`, `MFn`, `Enabled`; outputs also `Default`, `LockPrevious` and
//!   `LockRange`.
//! - Membership functions: MATLAB's (`trimf`, `gbellmf`, …), fuzzylite's own
//!   (`rampmf`, `cosinemf`, `discretemf`, `concavemf`, `spikemf`, `rectmf`,
//!   `binarymf`, `function`) and any fuzzylite class name (`Triangle`).
//!   One parameter beyond a shape's count is its height, as in fuzzylite 6
//!   (MATLAB ignores it: an old `trimf [-1 0 1 0]` is a zero-height term to
//!   fuzzylite and to us); further ones are ignored.
//! - Rules: `in… , out… (weight) : 1|2`. Indices may be written `1.000`; the
//!   fraction is a hedge (fuzzylite's codes, a superset of Octave's):
//!   `.05` somewhat, `.2` very, `.3` extremely, `.4` very very, `.01`
//!   seldom, `.99` any; a minus sign is `not` (`-2.3` = not extremely, term
//!   2). Octave evaluates `.3` as μ³ and any `.xy` as μ^x.y; fuzzylite's
//!   (and our) `extremely` is its S-curve, and other fractions are an error.
//!   Output indices take hedges too: they apply in the consequent.
//!
//! Integral defuzzifiers get fuzzylite's resolution of 100 midpoint samples
//! (MATLAB samples 101 points including the ends, so centroids can differ in
//! the third decimal); we follow fuzzylite.

use super::defuzz::{Defuzzifier, Weighting, DEFAULT_RESOLUTION};
use super::engine::{resolve_functions, EngineSpec, InputSpec, OutputSpec, RuleBlockSpec, RuleSpec, TermSpec};
use super::fll::{parse_number, valid_name};
use super::function::Function;
use super::ops::{is_eq, SNorm, TNorm};
use super::term::Term;
use crate::error::{excerpt, ControlError, Result};

fn perr(line: usize, message: impl Into<String>) -> ControlError {
    ControlError::Parse { line, message: message.into() }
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
        _ => return TNorm::from_name(s).ok_or_else(|| perr(line, format!("unknown T-norm method `{s}`"))),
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
        _ => return SNorm::from_name(s).ok_or_else(|| perr(line, format!("unknown S-norm method `{s}`"))),
    })
}

fn number(line: usize, what: &str, s: &str) -> Result<f64> {
    parse_number(s.trim()).ok_or_else(|| perr(line, format!("{what}: expected a number, found `{s}`")))
}

/// fuzzylite's `Op::isEq(value, 1.0)` reading of a 0/1 flag.
fn flag(line: usize, key: &str, s: &str) -> Result<bool> {
    Ok(is_eq(number(line, key, s)?, 1.0))
}

/// The fuzzylite class of a FIS membership-function type.
fn class_of(kind: &str) -> &str {
    match kind {
        "binarymf" => "Binary",
        "concavemf" => "Concave",
        "constant" => "Constant",
        "cosinemf" => "Cosine",
        "discretemf" => "Discrete",
        "function" => "Function",
        "gbellmf" => "Bell",
        "gaussmf" => "Gaussian",
        "gauss2mf" => "GaussianProduct",
        "linear" => "Linear",
        "pimf" => "PiShape",
        "rampmf" => "Ramp",
        "rectmf" => "Rectangle",
        "smf" => "SShape",
        "sigmf" => "Sigmoid",
        "dsigmf" => "SigmoidDifference",
        "psigmf" => "SigmoidProduct",
        "spikemf" => "Spike",
        "trapmf" => "Trapezoid",
        "trimf" => "Triangle",
        "zmf" => "ZShape",
        other => other,
    }
}

/// `name : type , [params]` → a term.
fn membership(line: usize, s: &str) -> Result<TermSpec> {
    let bad = || perr(line, format!("expected 'name':'type',[params], found `{s}`"));
    let s2: String = s.chars().filter(|&c| c != '[' && c != ']').collect();
    let parts: Vec<&str> = s2.split(':').collect();
    let [name, rest] = parts[..] else { return Err(bad()) };
    let parts: Vec<&str> = rest.split(',').collect();
    let [kind, params] = parts[..] else { return Err(bad()) };
    let (name, kind) = (valid_name(name), kind.trim());
    let class = class_of(kind);
    let tokens: Vec<&str> = params.split_whitespace().collect();
    let term = if class == "Function" {
        // fuzzylite joins a function's tokens without spaces
        Term::Function(Box::new(Function::parse(&tokens.concat()).map_err(|m| perr(line, format!("term `{name}`: {m}")))?))
    } else {
        let mut p = tokens.iter().map(|t| number(line, &format!("term `{name}`"), t)).collect::<Result<Vec<f64>>>()?;
        // MATLAB's parameter orders → fuzzylite's
        let order: &[usize] = match kind {
            "gbellmf" => &[2, 0, 1],
            "gaussmf" | "sigmf" => &[1, 0],
            "gauss2mf" => &[1, 0, 3, 2],
            "dsigmf" | "psigmf" => &[1, 0, 2, 3],
            _ => &[],
        };
        if p.len() >= order.len() {
            let head: Vec<f64> = order.iter().map(|&i| p[i]).collect();
            p[..order.len()].copy_from_slice(&head);
        }
        if let Some(n) = Term::required_parameters(class) {
            if class == "Constant" && p.len() != 1 {
                return Err(perr(line, format!("{kind} `{name}` takes 1 parameter, got {}", p.len())));
            }
            if p.len() < n {
                return Err(perr(line, format!("{kind} `{name}` takes {n} parameters, got {}", p.len())));
            }
            p.truncate(n + 1);
        }
        Term::from_parameters(class, &p).map_err(|m| perr(line, format!("{kind} `{name}`: {m}")))?
    };
    Ok(TermSpec { name, term })
}

struct Var {
    line: usize,
    name: String,
    enabled: bool,
    range: Option<(f64, f64)>,
    default_value: f64,
    lock_previous: bool,
    lock_range: bool,
    terms: Vec<TermSpec>,
}

impl Var {
    fn new(line: usize) -> Self {
        Var { line, name: "unnamed".into(), enabled: true, range: None, default_value: f64::NAN, lock_previous: false, lock_range: false, terms: vec![] }
    }
}

#[derive(PartialEq)]
enum Section {
    None,
    System,
    Input,
    Output,
    Rules,
}

/// Parses FIS text into a spec.
pub fn parse(text: &str) -> Result<EngineSpec> {
    let mut system: Vec<(usize, String, String)> = Vec::new();
    let mut inputs: Vec<Var> = Vec::new();
    let mut outputs: Vec<Var> = Vec::new();
    let mut rules: Vec<(usize, String)> = Vec::new();
    let mut section = Section::None;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.split("//").next().unwrap_or("");
        let l = l.split('#').next().unwrap_or("").trim();
        if l.is_empty() || l.starts_with('%') {
            continue;
        }
        let l = l.replace('\'', "");
        if l.starts_with('[') {
            section = if l.starts_with("[System]") {
                Section::System
            } else if l.starts_with("[Input") {
                inputs.push(Var::new(line));
                Section::Input
            } else if l.starts_with("[Output") {
                outputs.push(Var::new(line));
                Section::Output
            } else if l.starts_with("[Rules]") {
                Section::Rules
            } else {
                return Err(perr(line, format!("unknown section {l}")));
            };
            continue;
        }
        if section == Section::Rules {
            rules.push((line, l));
            continue;
        }
        let (k, v) = l.split_once('=').ok_or_else(|| perr(line, format!("expected key=value, found `{l}`")))?;
        let (k, v) = (k.trim(), v.trim());
        match section {
            Section::None => return Err(perr(line, format!("`{l}` does not belong to any section (expected [System] first)"))),
            Section::System => match k {
                "Name" | "Type" | "Version" | "NumInputs" | "NumOutputs" | "NumRules" | "NumMFs" | "AndMethod" | "OrMethod" | "ImpMethod" | "AggMethod" | "DefuzzMethod" => {
                    system.push((line, k.to_string(), v.replace('=', "")))
                }
                _ => return Err(perr(line, format!("unknown key `{k}` in [System]"))),
            },
            Section::Input | Section::Output => {
                let is_out = section == Section::Output;
                let var = if is_out { outputs.last_mut() } else { inputs.last_mut() }.ok_or_else(|| perr(line, "no variable"))?;
                match k {
                    "Name" => var.name = valid_name(v),
                    "Enabled" => var.enabled = flag(line, k, v)?,
                    "Range" => {
                        let r: Vec<&str> = v.trim_start_matches('[').trim_end_matches(']').split_whitespace().collect();
                        let [lo, hi] = r[..] else { return Err(perr(line, format!("Range takes [min max], found `{v}`"))) };
                        var.range = Some((number(line, k, lo)?, number(line, k, hi)?));
                    }
                    "NumMFs" => {}
                    _ if k.starts_with("MF") => var.terms.push(membership(line, v)?),
                    "Default" if is_out => var.default_value = number(line, k, v)?,
                    "LockPrevious" if is_out => var.lock_previous = flag(line, k, v)?,
                    "LockRange" if is_out => var.lock_range = flag(line, k, v)?,
                    _ => return Err(perr(line, format!("unknown key `{k}` in [{}]", if is_out { "Output" } else { "Input" }))),
                }
            }
            Section::Rules => unreachable!("handled above"),
        }
    }
    let get = |key: &str, default: &str| -> (usize, String) {
        system.iter().rev().find(|(_, k, _)| k == key).map(|(l, _, v)| (*l, v.trim().to_string())).unwrap_or((0, default.to_string()))
    };
    let (_, name) = get("Name", "fis");
    let (type_line, kind) = get("Type", "mamdani");
    // what MATLAB reads, and what fuzzylite 6's FisExporter writes (fuzzylite
    // itself reads any Type and ignores it: a typo would go unnoticed)
    const TYPES: [&str; 6] = ["mamdani", "sugeno", "tsukamoto", "inverse tsukamoto", "hybrid", "unknown"];
    if !TYPES.contains(&kind.to_ascii_lowercase().as_str()) {
        return Err(perr(type_line, format!("unknown Type `{kind}` (expected {})", TYPES.join(", "))));
    }
    let kind = kind.to_ascii_lowercase();
    // an empty method (`AndMethod=''`) is none, as in fuzzylite
    fn method<T>((line, m): (usize, String), parse: fn(usize, &str) -> Result<T>) -> Result<Option<T>> {
        if m.is_empty() {
            Ok(None)
        } else {
            parse(line, &m).map(Some)
        }
    }
    let conjunction = method(get("AndMethod", "min"), tnorm)?;
    let disjunction = method(get("OrMethod", "max"), snorm)?;
    let implication = method(get("ImpMethod", "min"), tnorm)?;
    let aggregation = method(get("AggMethod", "max"), snorm)?;
    let (l, dm) = get("DefuzzMethod", if kind == "sugeno" { "wtaver" } else { "centroid" });
    let r = DEFAULT_RESOLUTION;
    let defuzzifier = match dm.as_str() {
        "centroid" => Defuzzifier::Centroid(r),
        "bisector" => Defuzzifier::Bisector(r),
        "mom" => Defuzzifier::MeanOfMaximum(r),
        "som" => Defuzzifier::SmallestOfMaximum(r),
        "lom" => Defuzzifier::LargestOfMaximum(r),
        "wtaver" => Defuzzifier::WeightedAverage(Weighting::Automatic),
        "wtsum" => Defuzzifier::WeightedSum(Weighting::Automatic),
        d => Defuzzifier::parse(d, None).map_err(|_| perr(l, format!("unknown DefuzzMethod `{d}`")))?,
    };
    let range = |v: &Var| v.range.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
    let mut spec = EngineSpec { name: name.clone(), ..EngineSpec::default() };
    for v in &inputs {
        let (min, max) = range(v);
        spec.inputs.push(InputSpec { name: v.name.clone(), description: String::new(), enabled: v.enabled, min, max, lock_range: false, terms: v.terms.clone() });
    }
    for v in &outputs {
        let (min, max) = range(v);
        spec.outputs.push(OutputSpec {
            name: v.name.clone(),
            description: String::new(),
            enabled: v.enabled,
            min,
            max,
            lock_range: v.lock_range,
            aggregation,
            defuzzifier: Some(defuzzifier),
            default_value: v.default_value,
            lock_previous: v.lock_previous,
            terms: v.terms.clone(),
        });
    }
    // a Function's unknown variable is reported at its variable's section
    if let Err(m) = resolve_functions(&mut spec) {
        let at = inputs.iter().chain(&outputs).find(|v| m.starts_with(&format!("variable `{}` ", v.name))).map_or(0, |v| v.line);
        return Err(perr(at, m));
    }
    let mut block = RuleBlockSpec {
        name: String::new(),
        description: String::new(),
        enabled: true,
        conjunction,
        disjunction,
        implication,
        rules: vec![],
    };
    for (line, text) in rules {
        if let Some(rule) = fis_rule(line, &text, &inputs, &outputs)? {
            block.rules.push(RuleSpec { text: rule, line });
        }
    }
    spec.rule_blocks.push(block);
    Ok(spec)
}

/// One rule code → `var is [not] [hedges] [term]` (fuzzylite's
/// `FisImporter::translateProposition`); None for code 0.
fn proposition(code: f64, var: &Var) -> std::result::Result<Option<String>, String> {
    if is_eq(code, 0.0) {
        return Ok(None);
    }
    let index = code.abs().floor() as i64 - 1;
    let fraction = code.abs() % 1.0;
    if index >= var.terms.len() as i64 {
        return Err(format!("code {code} refers to term {} of `{}`, which has {}", index + 1, var.name, var.terms.len()));
    }
    let mut s = format!("{} is", var.name);
    if code < 0.0 {
        s += " not";
    }
    let hedge = [(0.01, " seldom"), (0.05, " somewhat"), (0.2, " very"), (0.3, " extremely"), (0.4, " very very"), (0.99, " any")]
        .into_iter()
        .find(|(f, _)| is_eq(fraction, *f));
    match hedge {
        Some((_, h)) => s += h,
        None if !is_eq(fraction, 0.0) => return Err(format!("code {code}: fraction {fraction:.4} is no hedge (.01 .05 .2 .3 .4 .99)")),
        None => {}
    }
    if index >= 0 {
        s += " ";
        s += &var.terms[index as usize].name;
    }
    Ok(Some(s))
}

/// `1 -2.3, 1 (0.5) : 1` → `if a is A1 and b is not extremely B2 then y is Y1 with 0.5`.
/// A rule whose input (or output) codes are all 0 can never fire: fuzzylite
/// keeps it unloaded, inert; we leave it out (None).
fn fis_rule(line: usize, text: &str, inputs: &[Var], outputs: &[Var]) -> Result<Option<String>> {
    let bad = |m: &str| perr(line, format!("rule `{}`: {m}", excerpt(text)));
    let (lhs, rest) = text.split_once(',').ok_or_else(|| bad("expected `inputs, outputs (weight) : connection`"))?;
    let (outs, conn) = rest.split_once(':').ok_or_else(|| bad("missing `: connection`"))?;
    let (outs, weight) = match outs.split_once('(') {
        Some((o, w)) => (o, number(line, "rule weight", w.trim().trim_end_matches(')'))?),
        None => (outs, 1.0),
    };
    let props = |codes: &str, vars: &[Var], what: &str| -> Result<Vec<String>> {
        let codes: Vec<&str> = codes.split_whitespace().collect();
        if codes.len() != vars.len() {
            return Err(bad(&format!("expected {} {what} codes, found {}", vars.len(), codes.len())));
        }
        let mut v = Vec::new();
        for (c, var) in codes.iter().zip(vars) {
            let code = number(line, &format!("rule `{}`", excerpt(text)), c)?;
            v.extend(proposition(code, var).map_err(|m| bad(&m))?);
        }
        Ok(v)
    };
    let ante = props(lhs, inputs, "input")?;
    let cons = props(outs, outputs, "output")?;
    if ante.is_empty() || cons.is_empty() {
        return Ok(None);
    }
    let join = match conn.trim() {
        _ if ante.len() == 1 => "and",
        "1" => "and",
        "2" => "or",
        c => return Err(bad(&format!("connection must be 1 (and) or 2 (or), found `{c}`"))),
    };
    let mut s = format!("if {} then {}", ante.join(&format!(" {join} ")), cons.join(" and "));
    if !is_eq(weight, 1.0) {
        s += &format!(" with {weight}");
    }
    Ok(Some(s))
}
