//! Rules in fuzzylite's syntax:
//! `if A is [hedges] T [and|or …] then Y is [hedges] U [and Z is V] [with w]`,
//! with parentheses, `and` binding tighter than `or`.
//!
//! The parser and the evaluator recurse, so a rule is bounded: at most
//! [`MAX_NESTING`] levels of parentheses and [`MAX_PROPOSITIONS`]
//! propositions (a longer rule is an error, never a stack overflow).

use super::ops::Hedge;

/// Deepest parenthesis nesting a rule may have.
pub const MAX_NESTING: usize = 64;
/// Most propositions a rule's antecedent may have.
pub const MAX_PROPOSITIONS: usize = 4096;

/// A proposition `variable is [hedges] term` (term absent after `any`).
#[derive(Debug, Clone, PartialEq)]
pub struct Proposition {
    /// Variable name.
    pub variable: String,
    /// Hedges as written, left to right (applied right to left).
    pub hedges: Vec<Hedge>,
    /// Term name; `None` only after `any`.
    pub term: Option<String>,
}

/// An antecedent expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A single proposition.
    Prop(Proposition),
    /// Conjunction.
    And(Box<Expr>, Box<Expr>),
    /// Disjunction.
    Or(Box<Expr>, Box<Expr>),
}

/// A parsed rule (names unresolved).
#[derive(Debug, Clone, PartialEq)]
pub struct ParsedRule {
    /// The `if` part.
    pub antecedent: Expr,
    /// The `then` part.
    pub consequents: Vec<Proposition>,
    /// `with w`; 1 when absent.
    pub weight: f64,
}

fn tokenize(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for ch in text.chars() {
        if ch == '(' || ch == ')' || ch.is_whitespace() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            if !ch.is_whitespace() {
                out.push(ch.to_string());
            }
        } else {
            cur.push(ch);
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

struct Parser {
    tokens: Vec<String>,
    pos: usize,
    depth: usize,
    propositions: usize,
}

impl Parser {
    fn peek(&self) -> Option<&str> {
        self.tokens.get(self.pos).map(String::as_str)
    }
    fn next(&mut self) -> Option<String> {
        let t = self.tokens.get(self.pos).cloned();
        self.pos += 1;
        t
    }
    fn expect(&mut self, want: &str) -> Result<(), String> {
        match self.next() {
            Some(t) if t == want => Ok(()),
            Some(t) => Err(format!("expected `{want}`, found `{t}`")),
            None => Err(format!("expected `{want}`, found the end of the rule")),
        }
    }
    fn proposition(&mut self, in_consequent: bool) -> Result<Proposition, String> {
        let variable = match self.next() {
            Some(t) if !is_keyword(&t) && t != "(" && t != ")" => t,
            Some(t) => return Err(format!("expected a variable name, found `{t}`")),
            None => return Err("expected a variable name, found the end of the rule".into()),
        };
        self.expect("is").map_err(|e| format!("{e} after `{variable}`"))?;
        let mut hedges = Vec::new();
        while let Some(h) = self.peek().and_then(Hedge::from_keyword) {
            self.pos += 1;
            hedges.push(h);
            if h == Hedge::Any {
                if in_consequent {
                    return Err("`any` cannot be used in a consequent".into());
                }
                return Ok(Proposition { variable, hedges, term: None });
            }
        }
        match self.next() {
            Some(t) if !is_keyword(&t) && t != "(" && t != ")" => Ok(Proposition { variable, hedges, term: Some(t) }),
            Some(t) => Err(format!("expected a term of `{variable}`, found `{t}`")),
            None => Err(format!("expected a term of `{variable}`, found the end of the rule")),
        }
    }
    fn primary(&mut self) -> Result<Expr, String> {
        if self.peek() == Some("(") {
            self.pos += 1;
            self.depth += 1;
            if self.depth > MAX_NESTING {
                return Err(format!("parentheses nested deeper than {MAX_NESTING}"));
            }
            let e = self.or_expr()?;
            self.expect(")")?;
            self.depth -= 1;
            return Ok(e);
        }
        self.propositions += 1;
        if self.propositions > MAX_PROPOSITIONS {
            return Err(format!("more than {MAX_PROPOSITIONS} propositions"));
        }
        Ok(Expr::Prop(self.proposition(false)?))
    }
    fn and_expr(&mut self) -> Result<Expr, String> {
        let mut left = self.primary()?;
        while self.peek() == Some("and") {
            self.pos += 1;
            left = Expr::And(Box::new(left), Box::new(self.primary()?));
        }
        Ok(left)
    }
    fn or_expr(&mut self) -> Result<Expr, String> {
        let mut left = self.and_expr()?;
        while self.peek() == Some("or") {
            self.pos += 1;
            left = Expr::Or(Box::new(left), Box::new(self.and_expr()?));
        }
        Ok(left)
    }
}

fn is_keyword(t: &str) -> bool {
    matches!(t, "if" | "then" | "and" | "or" | "with" | "is")
}

/// Parses one rule. The error says what was expected and what was found.
pub fn parse_rule(text: &str) -> Result<ParsedRule, String> {
    let mut p = Parser { tokens: tokenize(text), pos: 0, depth: 0, propositions: 0 };
    p.expect("if")?;
    let antecedent = p.or_expr()?;
    p.expect("then")?;
    let mut consequents = vec![p.proposition(true)?];
    while p.peek() == Some("and") {
        p.pos += 1;
        consequents.push(p.proposition(true)?);
    }
    let mut weight = 1.0;
    if p.peek() == Some("with") {
        p.pos += 1;
        let w = p.next().ok_or("expected a weight after `with`")?;
        weight = w.parse::<f64>().map_err(|_| format!("expected a number after `with`, found `{w}`"))?;
        if !(0.0..=1.0).contains(&weight) {
            return Err(format!("rule weight must be in [0, 1], got {weight}"));
        }
    }
    if let Some(t) = p.next() {
        return Err(format!("unexpected `{t}` after the consequent"));
    }
    Ok(ParsedRule { antecedent, consequents, weight })
}

impl Expr {
    /// Writes the expression back in rule syntax (parenthesising `or` under `and`).
    pub fn to_text(&self) -> String {
        match self {
            Expr::Prop(p) => p.to_text(),
            Expr::And(a, b) => {
                let wrap = |e: &Expr| match e {
                    Expr::Or(..) => format!("({})", e.to_text()),
                    _ => e.to_text(),
                };
                format!("{} and {}", wrap(a), wrap(b))
            }
            Expr::Or(a, b) => format!("{} or {}", a.to_text(), b.to_text()),
        }
    }
}

impl Proposition {
    /// `variable is hedges term`.
    pub fn to_text(&self) -> String {
        let mut s = format!("{} is", self.variable);
        for h in &self.hedges {
            s.push(' ');
            s.push_str(h.keyword());
        }
        if let Some(t) = &self.term {
            s.push(' ');
            s.push_str(t);
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn and_binds_tighter_than_or() {
        let r = parse_rule("if a is x or b is y and c is z then o is w").unwrap();
        assert!(matches!(r.antecedent, Expr::Or(_, ref rhs) if matches!(**rhs, Expr::And(..))));
        let r = parse_rule("if (a is x or b is y) and c is z then o is w with 0.5").unwrap();
        assert!(matches!(r.antecedent, Expr::And(..)));
        assert_eq!(r.weight, 0.5);
        assert_eq!(r.antecedent.to_text(), "(a is x or b is y) and c is z");
    }

    #[test]
    fn hedges_and_any() {
        let r = parse_rule("if a is not very x and b is any then o is somewhat w and p is q").unwrap();
        let Expr::And(l, rr) = &r.antecedent else { panic!() };
        assert_eq!(**l, Expr::Prop(Proposition { variable: "a".into(), hedges: vec![Hedge::Not, Hedge::Very], term: Some("x".into()) }));
        assert_eq!(**rr, Expr::Prop(Proposition { variable: "b".into(), hedges: vec![Hedge::Any], term: None }));
        assert_eq!(r.consequents.len(), 2);
    }

    #[test]
    fn syntax_errors_say_what_was_expected() {
        assert!(parse_rule("a is x then o is w").unwrap_err().contains("expected `if`"));
        assert!(parse_rule("if a x then o is w").unwrap_err().contains("expected `is`"));
        assert!(parse_rule("if a is x then").unwrap_err().contains("variable name"));
        assert!(parse_rule("if (a is x then o is w").unwrap_err().contains("`)`"));
        assert!(parse_rule("if a is x then o is w with 2").unwrap_err().contains("[0, 1]"));
        assert!(parse_rule("if a is x then o is w extra").unwrap_err().contains("unexpected"));
        let deep = format!("if {}a is x{} then o is w", "(".repeat(100_000), ")".repeat(100_000));
        assert!(parse_rule(&deep).unwrap_err().contains("nested deeper"));
        let long = format!("if {} then o is w", vec!["a is x"; MAX_PROPOSITIONS + 1].join(" and "));
        assert!(parse_rule(&long).unwrap_err().contains("propositions"));
    }
}
