//! fuzzylite's `Function` term: an arithmetic formula of `x` (the value the
//! term is evaluated at) and the engine's variables, e.g.
//! `sin(inputX)/inputX` or `lt(x, 0.5) * 2`.
//!
//! The grammar is fuzzylite 6's, quirks included, so that a formula means
//! here what it means there:
//! - operators, tightest first: `!` (logical not) and `~` (negation),
//!   prefix; `^` (right-associative); `*` `/` `%`; `+` `-` (binary only:
//!   write `~x` or `0-x`, as `-x` and `1e-3` do not parse in fuzzylite
//!   either); `and`; `or`;
//! - functions of one argument: `abs acos acosh asin asinh atan atanh ceil
//!   cos cosh exp fabs floor log log10 log1p round sin sinh sqrt tan tanh`;
//!   of two: `atan2 eq fmod ge gt le lt max min neq pow` (comparisons give
//!   1 or 0 within fuzzylite's 1e-6 tolerance);
//! - `and`/`or` give 1 when both/either operand equals 1, else 0.
//!
//! Parsing is fuzzylite's shunting-yard to postfix and evaluation runs the
//! postfix program on a value stack: both iterative, so no nesting depth can
//! overflow the call stack.

use super::ops::{is_eq, is_ge, is_gt, is_le, is_lt};

#[derive(Debug, Clone, Copy)]
enum Unary {
    Not,
    Negate,
    F(fn(f64) -> f64),
}

#[derive(Debug, Clone, Copy)]
enum Binary {
    F(fn(f64, f64) -> f64),
}

/// What an operator or function name stands for.
#[derive(Debug, Clone, Copy)]
enum Element {
    Unary(Unary),
    Binary(Binary),
}

/// An operator's or function's entry in fuzzylite's table.
#[derive(Debug, Clone, Copy)]
struct Info {
    element: Element,
    is_function: bool,
    precedence: i32,
    right_associative: bool,
}

fn bool_f(b: bool) -> f64 {
    if b {
        1.0
    } else {
        0.0
    }
}

fn nan_min(a: f64, b: f64) -> f64 {
    if a.is_nan() {
        b
    } else if b.is_nan() || a < b {
        a
    } else {
        b
    }
}

fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() {
        b
    } else if b.is_nan() || a > b {
        a
    } else {
        b
    }
}

fn round_half_away(x: f64) -> f64 {
    if x > 0.0 {
        (x + 0.5).floor()
    } else {
        (x - 0.5).ceil()
    }
}

/// The operators that fuzzylite spaces out before splitting a formula into tokens.
const SPACED: [&str; 11] = ["(", ")", ",", "!", "%", "*", "+", "-", "/", "^", "~"];

fn lookup(token: &str) -> Option<Info> {
    let op = |element, precedence, right_associative| Some(Info { element, is_function: false, precedence, right_associative });
    let bin = |f: fn(f64, f64) -> f64| Element::Binary(Binary::F(f));
    let un = |f: fn(f64) -> f64| Some(Info { element: Element::Unary(Unary::F(f)), is_function: true, precedence: 0, right_associative: false });
    let fun2 = |f: fn(f64, f64) -> f64| Some(Info { element: bin(f), is_function: true, precedence: 0, right_associative: false });
    match token {
        "!" => op(Element::Unary(Unary::Not), 100, true),
        "~" => op(Element::Unary(Unary::Negate), 100, true),
        "^" => op(bin(f64::powf), 90, true),
        "*" => op(bin(|a, b| a * b), 80, false),
        "/" => op(bin(|a, b| a / b), 80, false),
        "%" => op(bin(|a, b| a % b), 80, false),
        "+" => op(bin(|a, b| a + b), 70, false),
        "-" => op(bin(|a, b| a - b), 70, false),
        "and" => op(bin(|a, b| bool_f(is_eq(a, 1.0) && is_eq(b, 1.0))), 60, false),
        "or" => op(bin(|a, b| bool_f(is_eq(a, 1.0) || is_eq(b, 1.0))), 50, false),
        "gt" => fun2(|a, b| bool_f(is_gt(a, b))),
        "ge" => fun2(|a, b| bool_f(is_ge(a, b))),
        "eq" => fun2(|a, b| bool_f(is_eq(a, b))),
        "neq" => fun2(|a, b| bool_f(!is_eq(a, b))),
        "le" => fun2(|a, b| bool_f(is_le(a, b))),
        "lt" => fun2(|a, b| bool_f(is_lt(a, b))),
        "min" => fun2(nan_min),
        "max" => fun2(nan_max),
        "pow" => fun2(f64::powf),
        "atan2" => fun2(f64::atan2),
        "fmod" => fun2(|a, b| a % b),
        "acos" => un(f64::acos),
        "asin" => un(f64::asin),
        "atan" => un(f64::atan),
        "ceil" => un(f64::ceil),
        "cos" => un(f64::cos),
        "cosh" => un(f64::cosh),
        "exp" => un(f64::exp),
        "abs" | "fabs" => un(f64::abs),
        "floor" => un(f64::floor),
        "log" => un(f64::ln),
        "log10" => un(f64::log10),
        "round" => un(round_half_away),
        "sin" => un(f64::sin),
        "sinh" => un(f64::sinh),
        "sqrt" => un(f64::sqrt),
        "tan" => un(f64::tan),
        "tanh" => un(f64::tanh),
        "log1p" => un(f64::ln_1p),
        "acosh" => un(f64::acosh),
        "asinh" => un(f64::asinh),
        "atanh" => un(f64::atanh),
        _ => None,
    }
}

/// Whether a name is one of the formula language's functions or word
/// operators (`and`, `or`), which cannot name a variable in a formula.
pub fn is_reserved(name: &str) -> bool {
    lookup(name).is_some()
}

/// Where a formula's variable takes its value from.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Slot {
    /// The value the term is evaluated at.
    X,
    /// An input variable's current value.
    Input(usize),
    /// An output variable's current value (its previous one until defuzzified).
    Output(usize),
    /// Not resolved against an engine yet: evaluates to NaN.
    Unresolved,
}

#[derive(Debug, Clone)]
enum Code {
    Number(f64),
    Variable(usize),
    Apply(Element),
}

/// A parsed formula.
#[derive(Debug, Clone)]
pub struct Function {
    formula: String,
    code: Vec<Code>,
    names: Vec<String>,
    slots: Vec<Slot>,
    depth: usize,
}

impl PartialEq for Function {
    /// Same formula text, bound to the same variables.
    fn eq(&self, other: &Self) -> bool {
        self.formula == other.formula && self.slots == other.slots
    }
}

fn number(token: &str) -> Option<f64> {
    match token {
        "nan" => Some(f64::NAN),
        "inf" => Some(f64::INFINITY),
        _ if token.starts_with(|c: char| c.is_ascii_digit() || c == '.') => token.parse::<f64>().ok(),
        _ => None,
    }
}

/// A formula as error messages quote it: whole, or its first 60 characters.
fn quoted(formula: &str) -> String {
    match formula.char_indices().nth(60) {
        Some((i, _)) => format!("`{}…`", &formula[..i]),
        None => format!("`{formula}`"),
    }
}

impl Function {
    /// Parses a formula. The error says what is wrong, in one line.
    pub fn parse(formula: &str) -> Result<Function, String> {
        let formula = formula.trim();
        if formula.is_empty() {
            return Err("Function needs a formula".into());
        }
        let shown = quoted(formula);
        let mut spaced = formula.to_string();
        for s in SPACED {
            spaced = spaced.replace(s, &format!(" {s} "));
        }
        let tokens: Vec<&str> = spaced.split_whitespace().collect();
        let mismatch = || format!("mismatching parentheses in {shown}");
        // shunting-yard, step for step as fuzzylite 6's Function::toPostfix
        let mut queue: Vec<&str> = Vec::new();
        let mut stack: Vec<&str> = Vec::new();
        for (k, &token) in tokens.iter().enumerate() {
            let element = lookup(token);
            match (token, element) {
                ("(", _) => stack.push(token),
                (",", _) | (")", _) => {
                    while let Some(&top) = stack.last() {
                        if top == "(" {
                            break;
                        }
                        queue.push(top);
                        stack.pop();
                    }
                    if stack.last() != Some(&"(") {
                        return Err(mismatch());
                    }
                    if token == ")" {
                        stack.pop();
                        if let Some(&top) = stack.last() {
                            if lookup(top).is_some_and(|i| i.is_function) {
                                queue.push(top);
                                stack.pop();
                            }
                        }
                    }
                }
                (_, Some(info)) if info.is_function => stack.push(token),
                (_, Some(op1)) => {
                    while let Some(op2) = stack.last().and_then(|t| lookup(t)) {
                        if (!op1.right_associative && op1.precedence == op2.precedence) || op1.precedence < op2.precedence {
                            queue.extend(stack.pop());
                        } else {
                            break;
                        }
                    }
                    stack.push(token);
                }
                (_, None) => {
                    if tokens.get(k + 1) == Some(&"(") && number(token).is_none() {
                        return Err(format!("unknown function `{token}` in {shown}"));
                    }
                    queue.push(token);
                }
            }
        }
        while let Some(top) = stack.pop() {
            if top == "(" || top == ")" {
                return Err(mismatch());
            }
            queue.push(top);
        }
        let mut f = Function { formula: formula.to_string(), code: Vec::new(), names: Vec::new(), slots: Vec::new(), depth: 0 };
        let mut depth = 0usize;
        for token in queue {
            if let Some(info) = lookup(token) {
                let arity = if matches!(info.element, Element::Unary(_)) { 1 } else { 2 };
                if depth < arity {
                    let what = if info.is_function { "function" } else { "operator" };
                    return Err(format!("{what} `{token}` takes {arity} operand{} in {shown}", if arity == 1 { "" } else { "s" }));
                }
                depth -= arity - 1;
                f.code.push(Code::Apply(info.element));
            } else {
                match number(token) {
                    Some(v) => f.code.push(Code::Number(v)),
                    None => {
                        let i = f.names.iter().position(|n| n == token).unwrap_or_else(|| {
                            f.names.push(token.to_string());
                            f.names.len() - 1
                        });
                        f.code.push(Code::Variable(i));
                    }
                }
                depth += 1;
                f.depth = f.depth.max(depth);
            }
        }
        if depth != 1 {
            return Err(format!("ill-formed formula {shown}"));
        }
        f.slots = vec![Slot::Unresolved; f.names.len()];
        Ok(f)
    }

    /// The formula as written.
    pub fn formula(&self) -> &str {
        &self.formula
    }

    /// The variable names the formula reads, besides `x`.
    pub fn variables(&self) -> impl Iterator<Item = &str> {
        self.names.iter().map(String::as_str).filter(|n| *n != "x")
    }

    /// Binds each variable to an engine input or output by name (`x` is
    /// always the evaluation point, as in fuzzylite). Errors on an unknown name.
    pub fn resolve(&mut self, inputs: &[&str], outputs: &[&str]) -> Result<(), String> {
        for (name, slot) in self.names.iter().zip(self.slots.iter_mut()) {
            *slot = if name == "x" {
                Slot::X
            } else if let Some(i) = inputs.iter().position(|n| n == name) {
                Slot::Input(i)
            } else if let Some(o) = outputs.iter().position(|n| n == name) {
                Slot::Output(o)
            } else {
                let known: Vec<&str> = inputs.iter().chain(outputs).copied().collect();
                return Err(format!("unknown variable `{name}` in {} (known: x, {})", quoted(&self.formula), known.join(", ")));
            };
        }
        Ok(())
    }

    /// Evaluates at `x`, reading the engine's current input and output values
    /// (unresolved variables, or values not given, read as NaN).
    pub fn evaluate(&self, x: f64, inputs: &[f64], outputs: &[f64]) -> f64 {
        let mut stack: Vec<f64> = Vec::with_capacity(self.depth);
        for c in &self.code {
            match c {
                Code::Number(v) => stack.push(*v),
                Code::Variable(i) => stack.push(match self.slots[*i] {
                    Slot::X => x,
                    Slot::Input(k) => inputs.get(k).copied().unwrap_or(f64::NAN),
                    Slot::Output(k) => outputs.get(k).copied().unwrap_or(f64::NAN),
                    Slot::Unresolved if self.names[*i] == "x" => x,
                    Slot::Unresolved => f64::NAN,
                }),
                Code::Apply(Element::Unary(u)) => {
                    let a = stack.pop().unwrap_or(f64::NAN);
                    stack.push(match u {
                        Unary::Not => bool_f(!is_eq(a, 1.0)),
                        Unary::Negate => -a,
                        Unary::F(f) => f(a),
                    });
                }
                Code::Apply(Element::Binary(Binary::F(f))) => {
                    let b = stack.pop().unwrap_or(f64::NAN);
                    let a = stack.pop().unwrap_or(f64::NAN);
                    stack.push(f(a, b));
                }
            }
        }
        stack.pop().unwrap_or(f64::NAN)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(formula: &str, x: f64) -> f64 {
        Function::parse(formula).unwrap().evaluate(x, &[], &[])
    }

    #[test]
    fn precedence_and_associativity_follow_fuzzylite() {
        assert_eq!(eval("1+2*3", 0.0), 7.0);
        assert_eq!(eval("(1+2)*3", 0.0), 9.0);
        assert_eq!(eval("2^3^2", 0.0), 512.0, "^ is right-associative");
        assert_eq!(eval("10-4-3", 0.0), 3.0, "- is left-associative");
        assert_eq!(eval("~2^2", 0.0), 4.0, "~ binds tighter than ^ in fuzzylite");
        assert_eq!(eval("7%4", 0.0), 3.0);
        assert_eq!(eval("1 or 0 and 0", 0.0), 1.0, "and before or");
        assert_eq!(eval("!1", 0.0), 0.0);
        assert_eq!(eval("!0.5", 0.0), 1.0);
    }

    #[test]
    fn functions_of_one_and_two_arguments() {
        assert!((eval("sin(x)/x", 0.5) - 0.5f64.sin() / 0.5).abs() < 1e-15);
        assert_eq!(eval("lt(x, 0.5)", 0.4), 1.0);
        assert_eq!(eval("lt(x, 0.5)", 0.5), 0.0);
        assert_eq!(eval("max(x, 2) + min(1, x)", 3.0), 4.0);
        assert_eq!(eval("pow(2, 10)", 0.0), 1024.0);
        assert_eq!(eval("round(~2.5)", 0.0), -3.0, "half away from zero");
        assert_eq!(eval("fabs(x - 3)", 1.0), 2.0);
        assert_eq!(eval("max(nan, 2)", 0.0), 2.0, "fuzzylite's min/max skip NaN");
    }

    #[test]
    fn variables_resolve_by_name() {
        let mut f = Function::parse("a*x + out").unwrap();
        assert!(f.evaluate(2.0, &[3.0], &[1.0]).is_nan(), "unresolved reads NaN");
        f.resolve(&["a"], &["out"]).unwrap();
        assert_eq!(f.evaluate(2.0, &[3.0], &[1.0]), 7.0);
        let mut g = Function::parse("b + 1").unwrap();
        assert!(g.resolve(&["a"], &["out"]).unwrap_err().contains("unknown variable `b`"));
    }

    #[test]
    fn malformed_formulas_are_one_line_errors() {
        for (f, want) in [
            ("sin(x", "mismatching"),
            ("x)", "mismatching"),
            ("1 +", "takes 2 operands"),
            ("-x", "takes 2 operands"),
            ("foo(x)", "unknown function `foo`"),
            ("1 2", "ill-formed"),
            ("", "needs a formula"),
        ] {
            let e = Function::parse(f).unwrap_err();
            assert!(e.contains(want) && !e.contains('\n'), "{f}: {e}");
        }
    }

    #[test]
    fn deep_nesting_does_not_overflow() {
        let n = 200_000;
        let f = format!("{}x{}", "(".repeat(n), ")".repeat(n));
        assert_eq!(eval(&f, 1.5), 1.5);
        let g = format!("{}x", "~".repeat(n));
        assert_eq!(eval(&g, 1.5), 1.5);
        let h = format!("{}1", "sin(".repeat(1000)) + &")".repeat(999);
        assert!(Function::parse(&h).unwrap_err().contains("mismatching"));
    }
}
