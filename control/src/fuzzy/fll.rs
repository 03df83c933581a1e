//! fuzzylite Language (FLL): import and export.
//!
//! Variable and term names are normalised as fuzzylite does ([`valid_name`]).
//! A `Function` term takes the rest of its line as its formula
//! (`term: f Function sin(x)/x`); its variables are checked once the whole
//! file is read, and an unknown one is an error naming the term's line.

use super::defuzz::Defuzzifier;
use super::engine::{resolve_functions, EngineSpec, InputSpec, OutputSpec, RuleBlockSpec, RuleSpec, TermSpec};
use super::function::Function;
use super::ops::{SNorm, TNorm};
use super::term::Term;
use crate::error::{ControlError, Result};

fn perr(line: usize, message: impl Into<String>) -> ControlError {
    ControlError::Parse { line, message: message.into() }
}

/// Parses a number as fuzzylite writes it (`nan`, `inf`, `-inf` included).
pub fn parse_number(s: &str) -> Option<f64> {
    match s {
        "nan" | "NaN" => Some(f64::NAN),
        "inf" | "+inf" | "Inf" => Some(f64::INFINITY),
        "-inf" | "-Inf" => Some(f64::NEG_INFINITY),
        _ => s.parse::<f64>().ok(),
    }
}

/// fuzzylite's `Op::validName`: keeps ASCII letters, digits, `_` and `.`
/// (so `LDL-Level` becomes `LDLLevel`); a blank name becomes `unnamed`.
pub fn valid_name(name: &str) -> String {
    if name.trim().is_empty() {
        return "unnamed".into();
    }
    name.chars().filter(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '.').collect()
}

fn number(line: usize, key: &str, s: &str) -> Result<f64> {
    parse_number(s).ok_or_else(|| perr(line, format!("`{key}` expects a number, found `{s}`")))
}

fn boolean(line: usize, key: &str, s: &str) -> Result<bool> {
    match s {
        "true" => Ok(true),
        "false" => Ok(false),
        _ => Err(perr(line, format!("`{key}` expects true or false, found `{s}`"))),
    }
}

fn tnorm(line: usize, key: &str, s: &str) -> Result<Option<TNorm>> {
    if s == "none" || s.is_empty() {
        return Ok(None);
    }
    TNorm::from_name(s).map(Some).ok_or_else(|| perr(line, format!("`{key}`: unknown T-norm `{s}`")))
}

fn snorm(line: usize, key: &str, s: &str) -> Result<Option<SNorm>> {
    if s == "none" || s.is_empty() {
        return Ok(None);
    }
    SNorm::from_name(s).map(Some).ok_or_else(|| perr(line, format!("`{key}`: unknown S-norm `{s}`")))
}

fn term_line(line: usize, value: &str) -> Result<TermSpec> {
    let mut it = value.split_whitespace();
    let name = it.next().ok_or_else(|| perr(line, "`term` expects a name, a class and parameters"))?;
    let class = it.next().ok_or_else(|| perr(line, format!("term `{name}` has no class")))?;
    let name = valid_name(name);
    if class == "Function" {
        let formula = it.collect::<Vec<_>>().join(" ");
        let f = Function::parse(&formula).map_err(|m| perr(line, format!("term `{name}`: {m}")))?;
        return Ok(TermSpec { name, term: Term::Function(Box::new(f)) });
    }
    let params = it.map(|p| number(line, "term", p)).collect::<Result<Vec<f64>>>()?;
    let term = Term::from_parameters(class, &params).map_err(|m| perr(line, format!("term `{name}`: {m}")))?;
    Ok(TermSpec { name, term })
}

fn range(line: usize, value: &str) -> Result<(f64, f64)> {
    let v: Vec<&str> = value.split_whitespace().collect();
    if v.len() != 2 {
        return Err(perr(line, format!("`range` expects two numbers, found `{value}`")));
    }
    Ok((number(line, "range", v[0])?, number(line, "range", v[1])?))
}

enum Section {
    None,
    Engine,
    Input,
    Output,
    Block,
}

/// Parses FLL text into a spec. Errors carry the 1-based line.
pub fn parse(text: &str) -> Result<EngineSpec> {
    let mut spec = EngineSpec::default();
    let mut section = Section::None;
    // the line of each term, to name it when its formula cannot be resolved
    let mut term_lines: Vec<(String, String, usize)> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let (key, value) = content.split_once(':').ok_or_else(|| perr(line, format!("expected `key: value`, found `{content}`")))?;
        let (key, value) = (key.trim(), value.trim());
        match key {
            "Engine" => {
                spec.name = value.to_string();
                section = Section::Engine;
                continue;
            }
            "InputVariable" => {
                spec.inputs.push(InputSpec {
                    name: valid_name(value),
                    description: String::new(),
                    enabled: true,
                    min: f64::NEG_INFINITY,
                    max: f64::INFINITY,
                    lock_range: false,
                    terms: vec![],
                });
                section = Section::Input;
                continue;
            }
            "OutputVariable" => {
                spec.outputs.push(OutputSpec {
                    name: valid_name(value),
                    description: String::new(),
                    enabled: true,
                    min: f64::NEG_INFINITY,
                    max: f64::INFINITY,
                    lock_range: false,
                    aggregation: None,
                    defuzzifier: None,
                    default_value: f64::NAN,
                    lock_previous: false,
                    terms: vec![],
                });
                section = Section::Output;
                continue;
            }
            "RuleBlock" => {
                spec.rule_blocks.push(RuleBlockSpec {
                    name: value.to_string(),
                    description: String::new(),
                    enabled: true,
                    conjunction: None,
                    disjunction: None,
                    implication: None,
                    rules: vec![],
                });
                section = Section::Block;
                continue;
            }
            _ => {}
        }
        let unknown = || perr(line, format!("unknown key `{key}` here"));
        match section {
            Section::None => return Err(perr(line, format!("`{key}` before any `Engine:`, `InputVariable:`, `OutputVariable:` or `RuleBlock:`"))),
            Section::Engine => match key {
                "description" => spec.description = value.to_string(),
                _ => return Err(unknown()),
            },
            Section::Input => {
                let v = spec.inputs.last_mut().ok_or_else(unknown)?;
                match key {
                    "description" => v.description = value.to_string(),
                    "enabled" => v.enabled = boolean(line, key, value)?,
                    "range" => (v.min, v.max) = range(line, value)?,
                    "lock-range" => v.lock_range = boolean(line, key, value)?,
                    "term" => {
                        let t = term_line(line, value)?;
                        term_lines.push((v.name.clone(), t.name.clone(), line));
                        v.terms.push(t);
                    }
                    _ => return Err(unknown()),
                }
            }
            Section::Output => {
                let v = spec.outputs.last_mut().ok_or_else(unknown)?;
                match key {
                    "description" => v.description = value.to_string(),
                    "enabled" => v.enabled = boolean(line, key, value)?,
                    "range" => (v.min, v.max) = range(line, value)?,
                    "lock-range" => v.lock_range = boolean(line, key, value)?,
                    // `accumulation` is fuzzylite 5's name, still read by 6
                    "aggregation" | "accumulation" => v.aggregation = snorm(line, key, value)?,
                    "defuzzifier" => {
                        let mut it = value.split_whitespace();
                        v.defuzzifier = match it.next() {
                            None | Some("none") => None,
                            Some(name) => Some(Defuzzifier::parse(name, it.next()).map_err(|m| perr(line, m))?),
                        };
                    }
                    "default" => v.default_value = number(line, key, value)?,
                    "lock-previous" => v.lock_previous = boolean(line, key, value)?,
                    "lock-valid" => v.lock_previous = boolean(line, key, value)?,
                    "term" => {
                        let t = term_line(line, value)?;
                        term_lines.push((v.name.clone(), t.name.clone(), line));
                        v.terms.push(t);
                    }
                    _ => return Err(unknown()),
                }
            }
            Section::Block => {
                let b = spec.rule_blocks.last_mut().ok_or_else(unknown)?;
                match key {
                    "description" => b.description = value.to_string(),
                    "enabled" => b.enabled = boolean(line, key, value)?,
                    "conjunction" => b.conjunction = tnorm(line, key, value)?,
                    "disjunction" => b.disjunction = snorm(line, key, value)?,
                    "implication" => b.implication = tnorm(line, key, value)?,
                    // fuzzylite 5 wrote the implication T-norm as `activation`
                    "activation" if TNorm::from_name(value).is_some() => b.implication = TNorm::from_name(value),
                    "activation" => {
                        if !(value == "General" || value == "none" || value.is_empty()) {
                            return Err(perr(line, format!("activation `{value}` is not supported (only General)")));
                        }
                    }
                    "rule" => b.rules.push(RuleSpec { text: value.to_string(), line }),
                    _ => return Err(unknown()),
                }
            }
        }
    }
    if spec.name.is_empty() && spec.inputs.is_empty() {
        return Err(perr(1, "not an FLL engine (no `Engine:` or variables)"));
    }
    if let Err(m) = resolve_functions(&mut spec) {
        let at = term_lines.iter().find(|(v, t, _)| m.starts_with(&format!("variable `{v}` term `{t}`:"))).map_or(0, |x| x.2);
        return Err(perr(at, m));
    }
    Ok(spec)
}

/// Formats a number as fuzzylite does in FLL (`nan`, `inf`, `-inf`).
pub fn format_number(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v == f64::INFINITY {
        "inf".into()
    } else if v == f64::NEG_INFINITY {
        "-inf".into()
    } else {
        format!("{v}")
    }
}

/// Writes an engine as FLL (round-trips through [`parse`]).
pub fn export(spec: &EngineSpec) -> String {
    // Rust's `{}` is the shortest text that parses back to the same f64
    let num = format_number;
    let mut s = format!("Engine: {}\n", spec.name);
    if !spec.description.is_empty() {
        s += &format!("description: {}\n", spec.description);
    }
    let terms = |s: &mut String, ts: &[TermSpec]| {
        for t in ts {
            *s += &format!("  term: {} {} {}\n", t.name, t.term.class_name(), t.term.parameter_text());
        }
    };
    for v in &spec.inputs {
        s += &format!("InputVariable: {}\n", v.name);
        if !v.description.is_empty() {
            s += &format!("  description: {}\n", v.description);
        }
        s += &format!("  enabled: {}\n  range: {} {}\n  lock-range: {}\n", v.enabled, num(v.min), num(v.max), v.lock_range);
        terms(&mut s, &v.terms);
    }
    for v in &spec.outputs {
        s += &format!("OutputVariable: {}\n", v.name);
        if !v.description.is_empty() {
            s += &format!("  description: {}\n", v.description);
        }
        s += &format!("  enabled: {}\n  range: {} {}\n  lock-range: {}\n", v.enabled, num(v.min), num(v.max), v.lock_range);
        s += &format!("  aggregation: {}\n", v.aggregation.map_or("none", |a| a.name()));
        let d = match v.defuzzifier {
            None => "none".to_string(),
            Some(d) => match (d.resolution(), d.weighting()) {
                (Some(r), _) => format!("{} {r}", d.name()),
                (None, Some(w)) => format!("{} {}", d.name(), w.name()),
                (None, None) => d.name().to_string(),
            },
        };
        s += &format!("  defuzzifier: {d}\n  default: {}\n  lock-previous: {}\n", num(v.default_value), v.lock_previous);
        terms(&mut s, &v.terms);
    }
    for b in &spec.rule_blocks {
        s += &format!("RuleBlock: {}\n", b.name);
        if !b.description.is_empty() {
            s += &format!("  description: {}\n", b.description);
        }
        s += &format!(
            "  enabled: {}\n  conjunction: {}\n  disjunction: {}\n  implication: {}\n  activation: General\n",
            b.enabled,
            b.conjunction.map_or("none", |t| t.name()),
            b.disjunction.map_or("none", |t| t.name()),
            b.implication.map_or("none", |t| t.name())
        );
        for r in &b.rules {
            s += &format!("  rule: {}\n", r.text);
        }
    }
    s
}
