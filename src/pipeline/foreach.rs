//! `foreach`: one stage table written once, stamped out per loop value, for
//! chains whose steps differ only by an index (learning iterations).
//!
//! ```toml
//! [stages."step_gp{i}"]
//! kind = "gpr_train"
//! foreach = { i = [1, 2, 3] }
//! inputs = { train = ["step_data{1..i}.data"] }   # step_data1 … step_data{i}
//! params = { iteration = "{i}" }                  # a whole-string expression is a number
//! ```
//!
//! gives the stages `step_gp1`, `step_gp2`, `step_gp3`, exactly as if they had
//! been written by hand (same names, parameters and fingerprints), so a loop
//! is only notation. In the stage name, input references, output paths and
//! string parameters, `{v}`, `{v+N}` and `{v-N}` are the loop value (plus or
//! minus N); in a list input, an element with `{A..B}` (A, B a number or such
//! an expression; both ends included) stands for one element per value. A
//! stage may loop over several variables (every combination), and may also
//! have a `matrix`. Errors point at the template's lines.

use std::collections::BTreeMap;

/// Loop variable → value.
pub type Env = BTreeMap<String, i64>;

/// Why a template could not be expanded (the caller adds the place).
#[derive(Debug, Clone, PartialEq)]
pub struct TemplateError(pub String);

/// Every combination of the loop values, in key order then value order.
pub fn combinations(vars: &[(String, Vec<i64>)]) -> Vec<Env> {
    let mut out = vec![Env::new()];
    for (k, vs) in vars {
        out = out
            .into_iter()
            .flat_map(|e| {
                vs.iter().map(move |v| {
                    let mut e = e.clone();
                    e.insert(k.clone(), *v);
                    e
                })
            })
            .collect();
    }
    out
}

/// The value of `v`, `v+N`, `v-N` or a plain number.
fn eval(expr: &str, env: &Env) -> Result<i64, TemplateError> {
    let e = expr.trim();
    if let Ok(n) = e.parse::<i64>() {
        return Ok(n);
    }
    let (var, off) = match e.find(['+', '-']) {
        Some(i) => {
            let n: i64 = e[i + 1..]
                .trim()
                .parse()
                .map_err(|_| TemplateError(format!("`{{{expr}}}`: expected `v`, `v+N` or `v-N`")))?;
            (e[..i].trim(), if &e[i..i + 1] == "-" { -n } else { n })
        }
        None => (e, 0),
    };
    if var.is_empty() || !var.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(TemplateError(format!("`{{{expr}}}`: expected `v`, `v+N` or `v-N`")));
    }
    let v = env.get(var).ok_or_else(|| {
        let vars: Vec<&str> = env.keys().map(|s| s.as_str()).collect();
        TemplateError(format!(
            "`{{{expr}}}`: `{var}` is not a loop variable of this stage (foreach: {})",
            vars.join(", ")
        ))
    })?;
    Ok(v + off)
}

/// Replaces every `{expr}` in `s`. A `{A..B}` range is an error here.
pub fn subst(s: &str, env: &Env) -> Result<String, TemplateError> {
    let mut out = String::new();
    let mut rest = s;
    while let Some(open) = rest.find('{') {
        let close = rest[open..]
            .find('}')
            .map(|c| open + c)
            .ok_or_else(|| TemplateError(format!("`{s}`: `{{` without a closing `}}`")))?;
        let expr = &rest[open + 1..close];
        if expr.contains("..") {
            return Err(TemplateError(format!("`{s}`: a range `{{{expr}}}` is only allowed in a list input")));
        }
        out.push_str(&rest[..open]);
        out.push_str(&eval(expr, env)?.to_string());
        rest = &rest[close + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// One list element: every value of its `{A..B}` range (at most one, in any
/// of its `{…}`; the others are substituted as usual), or just itself.
pub fn subst_list_item(s: &str, env: &Env) -> Result<Vec<String>, TemplateError> {
    let mut range = None;
    let mut from = 0;
    while let Some(o) = s[from..].find('{').map(|o| from + o) {
        let Some(c) = s[o..].find('}').map(|c| o + c) else { break };
        if s[o + 1..c].contains("..") {
            range = Some((o, c));
            break;
        }
        from = c + 1;
    }
    let Some((open, close)) = range else {
        return Ok(vec![subst(s, env)?]);
    };
    let (a, b) = s[open + 1..close].split_once("..").expect("checked");
    let (a, b) = (eval(a, env)?, eval(b, env)?);
    (a..=b).map(|k| subst(&format!("{}{k}{}", &s[..open], &s[close + 1..]), env)).collect::<Result<Vec<_>, _>>()
}

/// A parameter value with every string substituted; a string that is one whole
/// `{expr}` becomes that integer.
pub fn subst_value(v: &toml::Value, env: &Env) -> Result<toml::Value, TemplateError> {
    Ok(match v {
        toml::Value::String(s) => {
            let t = s.trim();
            if t.starts_with('{') && t.ends_with('}') && t[1..].find('{').is_none() && !t.contains("..") {
                toml::Value::Integer(eval(&t[1..t.len() - 1], env)?)
            } else {
                toml::Value::String(subst(s, env)?)
            }
        }
        toml::Value::Array(a) => toml::Value::Array(a.iter().map(|x| subst_value(x, env)).collect::<Result<_, _>>()?),
        toml::Value::Table(t) => toml::Value::Table(
            t.iter().map(|(k, x)| Ok((k.clone(), subst_value(x, env)?))).collect::<Result<_, TemplateError>>()?,
        ),
        other => other.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(i: i64) -> Env {
        Env::from([("i".to_string(), i)])
    }

    #[test]
    fn names_offsets_and_ranges_expand() {
        assert_eq!(subst("step_rl{i-1}.policy", &env(3)).unwrap(), "step_rl2.policy");
        assert_eq!(subst("a{i}b{i+10}", &env(2)).unwrap(), "a2b12");
        assert_eq!(
            subst_list_item("step_data{1..i}.data", &env(3)).unwrap(),
            ["step_data1.data", "step_data2.data", "step_data3.data"]
        );
        assert_eq!(subst_list_item("d{i..i}.x", &env(2)).unwrap(), ["d2.x"]);
        // a range after another expression
        let env2 = Env::from([("g".to_string(), 4), ("i".to_string(), 3)]);
        assert_eq!(subst_list_item("w_g{g}_d{2..i}.x", &env2).unwrap(), ["w_g4_d2.x", "w_g4_d3.x"]);
        assert!(subst_list_item("d{3..i}.x", &env(2)).unwrap().is_empty());
        assert_eq!(subst_value(&toml::Value::String("{i}".into()), &env(4)).unwrap(), toml::Value::Integer(4));
        assert_eq!(
            subst_value(&toml::Value::String("it{i}".into()), &env(4)).unwrap(),
            toml::Value::String("it4".into())
        );
    }

    #[test]
    fn mistakes_say_what_was_expected() {
        assert!(subst("x{j}", &env(1))
            .unwrap_err()
            .0
            .contains("`j` is not a loop variable of this stage (foreach: i)"));
        assert!(subst("x{i*2}", &env(1)).unwrap_err().0.contains("expected `v`, `v+N` or `v-N`"));
        assert!(subst("x{i", &env(1)).unwrap_err().0.contains("without a closing"));
        assert!(subst("x{1..i}", &env(1)).unwrap_err().0.contains("only allowed in a list input"));
    }

    #[test]
    fn several_variables_give_every_combination() {
        let c = combinations(&[("a".into(), vec![1, 2]), ("b".into(), vec![5, 6, 7])]);
        assert_eq!(c.len(), 6);
        assert_eq!(c[4], Env::from([("a".into(), 2), ("b".into(), 6)]));
    }
}
