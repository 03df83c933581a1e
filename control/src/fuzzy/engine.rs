//! Engine definition ([`EngineSpec`], plain data built in code or parsed
//! from FLL/FIS) and the compiled, evaluable [`Engine`].
//!
//! Inference follows fuzzylite 6: a rule fires when `weight × antecedent`
//! is greater than 0 (within [`MACHEPS`](super::ops::MACHEPS)); each fired
//! rule adds its consequent terms, activated by the implication, to the
//! output's fuzzy set; the aggregation combines them starting from 0; the
//! defuzzifier samples the result. An output with no fired rule takes its
//! `default` value (or its previous value with `lock-previous`).
//!
//! As in fuzzylite, a rule's conclusions share one running degree: each
//! conclusion's hedges modify it before its term is activated, so in
//! `then a is very X and b is somewhat Y`, Y gets somewhat(very(w)).
//! Weighted defuzzifiers take z from each activated term: its membership at
//! the degree (Takagi–Sugeno) or its Tsukamoto inverse
//! ([`Term::tsukamoto`](super::term::Term::tsukamoto)).
//!
//! Speed: the engine samples every output term on the defuzzifier's grid
//! once, when compiled, so an evaluation only combines stored samples
//! with the activation degrees. With Maximum aggregation, rules sharing a
//! term merge first (`max_i I(μ, dᵢ) = I(μ, max_i dᵢ)` for every monotone
//! T-norm), which is exact, not an approximation.

use super::defuzz::{integral, sample_x, Defuzzifier, Weighting};
use super::ops::{is_gt, Hedge, SNorm, TNorm};
use super::rule::{parse_rule, Expr, Proposition};
use super::term::Term;
use crate::error::{excerpt, ControlError, Result};

/// A named term of a variable.
#[derive(Debug, Clone, PartialEq)]
pub struct TermSpec {
    /// Term name. Names may repeat within a variable (fuzzylite keeps
    /// duplicates); a rule naming one uses the first.
    pub name: String,
    /// Its membership function.
    pub term: Term,
}

/// An input variable.
#[derive(Debug, Clone, PartialEq)]
pub struct InputSpec {
    /// Variable name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// A proposition on a disabled input is 0 (fuzzylite), `any` included.
    pub enabled: bool,
    /// Range lower end.
    pub min: f64,
    /// Range upper end.
    pub max: f64,
    /// Clamp input values into the range.
    pub lock_range: bool,
    /// Terms.
    pub terms: Vec<TermSpec>,
}

/// An output variable.
#[derive(Debug, Clone, PartialEq)]
pub struct OutputSpec {
    /// Variable name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// A disabled output is not computed (its value is NaN); rules do not
    /// activate it and propositions on it are 0.
    pub enabled: bool,
    /// Range lower end.
    pub min: f64,
    /// Range upper end.
    pub max: f64,
    /// Clamp the defuzzified value into the range.
    pub lock_range: bool,
    /// Aggregation of activated terms (Mamdani); None for Takagi–Sugeno.
    pub aggregation: Option<SNorm>,
    /// Defuzzifier.
    pub defuzzifier: Option<Defuzzifier>,
    /// Value when no rule fires (NaN allowed).
    pub default_value: f64,
    /// Keep the previous value when no rule fires.
    pub lock_previous: bool,
    /// Terms.
    pub terms: Vec<TermSpec>,
}

/// A rule as text, with the line it came from (0 when built in code).
#[derive(Debug, Clone, PartialEq)]
pub struct RuleSpec {
    /// The rule text.
    pub text: String,
    /// 1-based line in the source file, 0 if none.
    pub line: usize,
}

/// A block of rules sharing operators.
#[derive(Debug, Clone, PartialEq)]
pub struct RuleBlockSpec {
    /// Block name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Disabled blocks do not fire.
    pub enabled: bool,
    /// T-norm for `and`.
    pub conjunction: Option<TNorm>,
    /// S-norm for `or`.
    pub disjunction: Option<SNorm>,
    /// T-norm that activates consequent terms (Mamdani).
    pub implication: Option<TNorm>,
    /// The rules.
    pub rules: Vec<RuleSpec>,
}

/// A whole engine as data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EngineSpec {
    /// Engine name.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Inputs, in order.
    pub inputs: Vec<InputSpec>,
    /// Outputs, in order.
    pub outputs: Vec<OutputSpec>,
    /// Rule blocks, in order.
    pub rule_blocks: Vec<RuleBlockSpec>,
}

#[derive(Debug, Clone)]
enum Node {
    Input { var: usize, term: Option<usize>, hedges: Vec<Hedge> },
    Output { var: usize, term: usize, hedges: Vec<Hedge> },
    And(Box<Node>, Box<Node>),
    Or(Box<Node>, Box<Node>),
}

#[derive(Debug, Clone)]
struct Consequent {
    output: usize,
    term: usize,
    hedges: Vec<Hedge>,
}

#[derive(Debug, Clone)]
struct Rule {
    antecedent: Node,
    consequents: Vec<Consequent>,
    weight: f64,
}

#[derive(Debug, Clone)]
struct Block {
    enabled: bool,
    conjunction: Option<TNorm>,
    disjunction: Option<SNorm>,
    implication: Option<TNorm>,
    rules: Vec<Rule>,
}

#[derive(Debug, Clone, Copy)]
struct Activation {
    term: usize,
    degree: f64,
    implication: Option<TNorm>,
}

#[derive(Debug, Clone)]
struct OutputState {
    aggregation: Option<SNorm>,
    /// `grid[term]` = term samples at the defuzzifier's x (integral only);
    /// None for a term that reads the engine's variables (sampled per call).
    grid: Vec<Option<Vec<f64>>>,
    activations: Vec<Activation>,
    merged: Vec<f64>,
    samples: Vec<f64>,
    scratch: Vec<f64>,
    previous: f64,
}

/// A compiled engine: validated, names resolved, output terms pre-sampled.
#[derive(Debug, Clone)]
pub struct Engine {
    spec: EngineSpec,
    blocks: Vec<Block>,
    outputs: Vec<OutputState>,
    input_values: Vec<f64>,
    input_mu: Vec<Vec<f64>>,
    values: Vec<f64>,
}

fn err_at(line: usize, message: String) -> ControlError {
    if line > 0 {
        ControlError::Parse { line, message }
    } else {
        ControlError::Fuzzy(message)
    }
}

impl Engine {
    /// Validates and compiles a spec. Errors name the rule's line (when it
    /// came from a file) and the unknown variable or term.
    pub fn new(spec: EngineSpec) -> Result<Self> {
        let fuzzy = |m: String| ControlError::Fuzzy(m);
        let mut spec = spec;
        resolve_functions(&mut spec).map_err(fuzzy)?;
        if spec.inputs.is_empty() || spec.outputs.is_empty() {
            return Err(fuzzy(format!("engine `{}` needs at least one input and one output", spec.name)));
        }
        let mut names = std::collections::HashSet::new();
        for (name, lo, hi) in spec.inputs.iter().map(|v| (&v.name, v.min, v.max)).chain(spec.outputs.iter().map(|v| (&v.name, v.min, v.max))) {
            if !names.insert(name.clone()) {
                return Err(fuzzy(format!("variable `{name}` is defined twice")));
            }
            if lo.is_nan() || hi.is_nan() || lo > hi {
                return Err(fuzzy(format!("variable `{name}` has an invalid range [{lo}, {hi}]")));
            }
        }
        let n_in = spec.inputs.len();
        for v in spec.inputs.iter().map(|v| (&v.name, &v.terms)).chain(spec.outputs.iter().map(|v| (&v.name, &v.terms))) {
            for t in v.1 {
                // a NaN vertex makes every membership NaN: the term could never fire
                if t.term.parameters().iter().any(|p| p.is_nan()) {
                    return Err(fuzzy(format!("variable `{}` term `{}`: {} {} has a NaN parameter", v.0, t.name, t.term.class_name(), t.term.parameter_text())));
                }
                if let Term::Linear { coefficients } = &t.term {
                    if coefficients.len() != n_in && coefficients.len() != n_in + 1 {
                        return Err(fuzzy(format!(
                            "variable `{}` term `{}`: Linear needs {n_in} coefficients (one per input) plus an optional constant, got {}",
                            v.0,
                            t.name,
                            coefficients.len()
                        )));
                    }
                }
            }
        }
        for v in &spec.outputs {
            match v.defuzzifier {
                None => return Err(fuzzy(format!("output `{}` has no defuzzifier", v.name))),
                Some(d) if d.resolution().is_some() => {
                    if v.aggregation.is_none() {
                        return Err(fuzzy(format!("output `{}` uses {} but has no aggregation", v.name, d.name())));
                    }
                    if !(v.min.is_finite() && v.max.is_finite()) {
                        return Err(fuzzy(format!("output `{}` needs a finite range for {}", v.name, d.name())));
                    }
                }
                Some(_) => {}
            }
        }
        let mut blocks = Vec::new();
        for b in &spec.rule_blocks {
            let mut rules = Vec::new();
            for r in &b.rules {
                let parsed = parse_rule(&r.text).map_err(|m| err_at(r.line, format!("rule `{}`: {m}", excerpt(&r.text))))?;
                let antecedent = compile_expr(&spec, b, &parsed.antecedent).map_err(|m| err_at(r.line, format!("rule `{}`: {m}", excerpt(&r.text))))?;
                let mut consequents = Vec::new();
                for c in &parsed.consequents {
                    let (output, term) = resolve_output(&spec, c).map_err(|m| err_at(r.line, format!("rule `{}`: {m}", excerpt(&r.text))))?;
                    let out = &spec.outputs[output];
                    if out.defuzzifier.and_then(|d| d.resolution()).is_some() && b.implication.is_none() {
                        return Err(err_at(r.line, format!("rule `{}`: output `{}` is Mamdani but rule block `{}` has no implication", excerpt(&r.text), out.name, b.name)));
                    }
                    consequents.push(Consequent { output, term, hedges: c.hedges.clone() });
                }
                rules.push(Rule { antecedent, consequents, weight: parsed.weight });
            }
            blocks.push(Block { enabled: b.enabled, conjunction: b.conjunction, disjunction: b.disjunction, implication: b.implication, rules });
        }
        if blocks.iter().all(|b| b.rules.is_empty()) {
            return Err(fuzzy(format!("engine `{}` has no rules: every output would stay at its default", spec.name)));
        }
        let outputs = spec
            .outputs
            .iter()
            .map(|v| {
                let grid = match v.defuzzifier.and_then(|d| d.resolution()) {
                    Some(r) => v.terms.iter().map(|t| (!t.term.is_dynamic()).then(|| sample_x(v.min, v.max, r).map(|x| t.term.membership(x, &[])).collect())).collect(),
                    None => Vec::new(),
                };
                let res = v.defuzzifier.and_then(|d| d.resolution()).unwrap_or(0);
                OutputState {
                    aggregation: v.aggregation,
                    grid,
                    activations: Vec::new(),
                    merged: vec![0.0; v.terms.len()],
                    samples: vec![0.0; res],
                    scratch: vec![0.0; res],
                    previous: f64::NAN,
                }
            })
            .collect();
        let input_mu = spec.inputs.iter().map(|v| vec![0.0; v.terms.len()]).collect();
        Ok(Self { values: vec![f64::NAN; spec.outputs.len()], input_values: vec![f64::NAN; n_in], input_mu, blocks, outputs, spec })
    }

    /// The definition this engine was compiled from.
    pub fn spec(&self) -> &EngineSpec {
        &self.spec
    }

    /// Input variable names, in order.
    pub fn input_names(&self) -> Vec<&str> {
        self.spec.inputs.iter().map(|v| v.name.as_str()).collect()
    }

    /// Output variable names, in order.
    pub fn output_names(&self) -> Vec<&str> {
        self.spec.outputs.iter().map(|v| v.name.as_str()).collect()
    }

    /// Fails unless the inputs and outputs are exactly these names, in this order.
    pub fn expect_signals(&self, inputs: &[&str], outputs: &[&str]) -> Result<()> {
        if self.input_names() != inputs || self.output_names() != outputs {
            return Err(ControlError::Fuzzy(format!(
                "engine `{}` has inputs [{}] and outputs [{}]; this controller expects inputs [{}] and outputs [{}]",
                self.spec.name,
                self.input_names().join(", "),
                self.output_names().join(", "),
                inputs.join(", "),
                outputs.join(", ")
            )));
        }
        Ok(())
    }

    /// Evaluates the engine. A NaN input is an error (it would otherwise
    /// silently switch propositions off); the outputs are returned in order.
    /// An output where no rule fires takes its default value, which may be NaN.
    pub fn process(&mut self, inputs: &[f64]) -> Result<&[f64]> {
        if inputs.len() != self.spec.inputs.len() {
            return Err(ControlError::Fuzzy(format!("expected {} inputs, got {}", self.spec.inputs.len(), inputs.len())));
        }
        for (i, (&x, v)) in inputs.iter().zip(&self.spec.inputs).enumerate() {
            if x.is_nan() {
                return Err(ControlError::Fuzzy(format!("input `{}` is NaN", v.name)));
            }
            self.input_values[i] = if v.lock_range { x.clamp(v.min, v.max) } else { x };
        }
        // after all inputs are set: a Function term may read any of them
        for (i, v) in self.spec.inputs.iter().enumerate() {
            let x = self.input_values[i];
            for (mu, t) in self.input_mu[i].iter_mut().zip(&v.terms) {
                *mu = t.term.membership_in(x, &self.input_values, &self.values);
            }
        }
        for o in &mut self.outputs {
            o.activations.clear();
        }
        for b in &self.blocks {
            if !b.enabled {
                continue;
            }
            for r in &b.rules {
                let mut degree = r.weight * eval(&r.antecedent, b, &self.input_mu, &self.outputs, &self.spec);
                if !is_gt(degree, 0.0) {
                    continue;
                }
                // fuzzylite's Consequent::modify: each conclusion's hedges
                // modify the running degree, so they pile up left to right
                for c in &r.consequents {
                    if !self.spec.outputs[c.output].enabled {
                        continue;
                    }
                    degree = c.hedges.iter().rev().fold(degree, |acc, h| h.apply(acc));
                    self.outputs[c.output].activations.push(Activation { term: c.term, degree, implication: b.implication });
                }
            }
        }
        for (k, (v, o)) in self.spec.outputs.iter().zip(self.outputs.iter_mut()).enumerate() {
            if !v.enabled {
                self.values[k] = f64::NAN;
                continue;
            }
            let mut value = if o.activations.is_empty() {
                if v.lock_previous && o.previous.is_finite() {
                    o.previous
                } else {
                    v.default_value
                }
            } else {
                // outputs before this one already hold their new value, this
                // one and later ones their previous one (fuzzylite's order)
                defuzzify(v, o, &self.input_values, &self.values)
            };
            if v.lock_range && value.is_finite() {
                value = value.clamp(v.min, v.max);
            }
            if value.is_finite() {
                o.previous = value;
            }
            self.values[k] = value;
        }
        Ok(&self.values)
    }
}

fn defuzzify(v: &OutputSpec, o: &mut OutputState, inputs: &[f64], outputs: &[f64]) -> f64 {
    let Some(def) = v.defuzzifier else { return f64::NAN };
    if let Some(weighting) = def.weighting() {
        let (mut sum, mut weights) = (0.0, 0.0);
        for a in &o.activations {
            let term = &v.terms[a.term].term;
            let z = match weighting {
                Weighting::TakagiSugeno => term.membership_in(a.degree, inputs, outputs),
                Weighting::Tsukamoto | Weighting::Automatic => term.tsukamoto(a.degree, v.min, v.max, inputs, outputs),
            };
            sum += a.degree * z;
            weights += a.degree;
        }
        return if matches!(def, Defuzzifier::WeightedSum(_)) { sum } else { sum / weights };
    }
    let OutputState { grid, activations, merged, samples, scratch, .. } = o;
    // a term's samples: precomputed, or taken now for a variable-dependent term
    fn term_samples<'a>(grid: &'a [Option<Vec<f64>>], scratch: &'a mut [f64], v: &OutputSpec, t: usize, vars: (&[f64], &[f64])) -> &'a [f64] {
        match &grid[t] {
            Some(g) => g,
            None => {
                let res = scratch.len();
                for (y, x) in scratch.iter_mut().zip(sample_x(v.min, v.max, res)) {
                    *y = v.terms[t].term.membership_in(x, vars.0, vars.1);
                }
                scratch
            }
        }
    }
    let agg = v.aggregation.unwrap_or(SNorm::Maximum);
    samples.iter_mut().for_each(|y| *y = 0.0);
    let same_implication = activations.windows(2).all(|w| w[0].implication == w[1].implication);
    if agg == SNorm::Maximum && same_implication {
        merged.iter_mut().for_each(|d| *d = 0.0);
        for a in activations.iter() {
            merged[a.term] = merged[a.term].max(a.degree);
        }
        let imp = activations[0].implication.unwrap_or(TNorm::Minimum);
        for (t, &d) in merged.iter().enumerate() {
            if d > 0.0 {
                accumulate(samples, term_samples(grid, scratch, v, t, (inputs, outputs)), d, imp, agg);
            }
        }
    } else {
        for a in activations.iter() {
            accumulate(samples, term_samples(grid, scratch, v, a.term, (inputs, outputs)), a.degree, a.implication.unwrap_or(TNorm::Minimum), agg);
        }
    }
    integral(def, samples, v.min, v.max)
}

#[inline]
fn accumulate(y: &mut [f64], mu: &[f64], d: f64, imp: TNorm, agg: SNorm) {
    match (imp, agg) {
        (TNorm::Minimum, SNorm::Maximum) => y.iter_mut().zip(mu).for_each(|(y, &m)| *y = y.max(m.min(d))),
        (TNorm::AlgebraicProduct, SNorm::Maximum) => y.iter_mut().zip(mu).for_each(|(y, &m)| *y = y.max(m * d)),
        _ => y.iter_mut().zip(mu).for_each(|(y, &m)| *y = agg.compute(*y, imp.compute(m, d))),
    }
}

fn eval(n: &Node, b: &Block, input_mu: &[Vec<f64>], outputs: &[OutputState], spec: &EngineSpec) -> f64 {
    match n {
        Node::Input { var, .. } if !spec.inputs[*var].enabled => 0.0,
        Node::Output { var, .. } if !spec.outputs[*var].enabled => 0.0,
        Node::Input { var, term, hedges } => {
            let mu = term.map_or(f64::NAN, |t| input_mu[*var][t]);
            hedges.iter().rev().fold(mu, |acc, h| h.apply(acc))
        }
        Node::Output { var, term, hedges } => {
            // degree of a term in an output's fuzzy set so far (chained
            // engines), as fuzzylite's Aggregated::activationDegree computes it
            let out = &outputs[*var];
            let mu = out.activations.iter().filter(|a| a.term == *term).fold(0.0, |acc: f64, a| match out.aggregation {
                Some(s) => s.compute(acc, a.degree),
                None => acc + a.degree,
            });
            hedges.iter().rev().fold(mu, |acc, h| h.apply(acc))
        }
        Node::And(l, r) => b.conjunction.map_or(f64::NAN, |t| t.compute(eval(l, b, input_mu, outputs, spec), eval(r, b, input_mu, outputs, spec))),
        Node::Or(l, r) => b.disjunction.map_or(f64::NAN, |s| s.compute(eval(l, b, input_mu, outputs, spec), eval(r, b, input_mu, outputs, spec))),
    }
}

fn compile_expr(spec: &EngineSpec, b: &RuleBlockSpec, e: &Expr) -> std::result::Result<Node, String> {
    Ok(match e {
        Expr::And(l, r) => {
            if b.conjunction.is_none() {
                return Err(format!("uses `and` but rule block `{}` has conjunction: none", b.name));
            }
            Node::And(Box::new(compile_expr(spec, b, l)?), Box::new(compile_expr(spec, b, r)?))
        }
        Expr::Or(l, r) => {
            if b.disjunction.is_none() {
                return Err(format!("uses `or` but rule block `{}` has disjunction: none", b.name));
            }
            Node::Or(Box::new(compile_expr(spec, b, l)?), Box::new(compile_expr(spec, b, r)?))
        }
        Expr::Prop(p) => {
            if let Some(var) = spec.inputs.iter().position(|v| v.name == p.variable) {
                let term = match &p.term {
                    None => None,
                    Some(t) => Some(
                        spec.inputs[var]
                            .terms
                            .iter()
                            .position(|x| &x.name == t)
                            .ok_or_else(|| unknown_term(t, &p.variable, &spec.inputs[var].terms))?,
                    ),
                };
                Node::Input { var, term, hedges: p.hedges.clone() }
            } else if let Some(var) = spec.outputs.iter().position(|v| v.name == p.variable) {
                let t = p.term.as_deref().ok_or("`any` is only for inputs")?;
                let term = spec.outputs[var].terms.iter().position(|x| x.name == t).ok_or_else(|| unknown_term(t, &p.variable, &spec.outputs[var].terms))?;
                Node::Output { var, term, hedges: p.hedges.clone() }
            } else {
                return Err(unknown_variable(&p.variable, spec));
            }
        }
    })
}

fn resolve_output(spec: &EngineSpec, p: &Proposition) -> std::result::Result<(usize, usize), String> {
    let var = spec.outputs.iter().position(|v| v.name == p.variable).ok_or_else(|| {
        if spec.inputs.iter().any(|v| v.name == p.variable) {
            format!("`{}` is an input and cannot appear after `then`", p.variable)
        } else {
            unknown_variable(&p.variable, spec)
        }
    })?;
    let t = p.term.as_deref().unwrap_or("");
    let term = spec.outputs[var].terms.iter().position(|x| x.name == t).ok_or_else(|| unknown_term(t, &p.variable, &spec.outputs[var].terms))?;
    Ok((var, term))
}

fn unknown_variable(name: &str, spec: &EngineSpec) -> String {
    let known: Vec<&str> = spec.inputs.iter().map(|v| v.name.as_str()).chain(spec.outputs.iter().map(|v| v.name.as_str())).collect();
    format!("unknown variable `{name}` (known: {})", known.join(", "))
}

fn unknown_term(term: &str, var: &str, terms: &[TermSpec]) -> String {
    let known: Vec<&str> = terms.iter().map(|t| t.name.as_str()).collect();
    format!("unknown term `{term}` of `{var}` (known: {})", known.join(", "))
}

/// Binds every Function term's variables to the engine's inputs and outputs.
/// The error names the variable, the term and the unknown name.
pub fn resolve_functions(spec: &mut EngineSpec) -> std::result::Result<(), String> {
    let inputs: Vec<String> = spec.inputs.iter().map(|v| v.name.clone()).collect();
    let outputs: Vec<String> = spec.outputs.iter().map(|v| v.name.clone()).collect();
    let (i, o): (Vec<&str>, Vec<&str>) = (inputs.iter().map(String::as_str).collect(), outputs.iter().map(String::as_str).collect());
    let vars = spec.inputs.iter_mut().map(|v| (&v.name, &mut v.terms)).chain(spec.outputs.iter_mut().map(|v| (&v.name, &mut v.terms)));
    for (name, terms) in vars {
        for t in terms.iter_mut() {
            if let Term::Function(f) = &mut t.term {
                f.resolve(&i, &o).map_err(|m| format!("variable `{name}` term `{}`: {m}", t.name))?;
            }
        }
    }
    Ok(())
}
