//! Launch substitutions: `$(var NAME)`, `$(env NAME [DEFAULT])`, `$(optenv NAME [DEFAULT])`,
//! `$(dirname)` and, of ROS 2's `$(eval EXPR)`, the integer comparisons a launch file needs
//! to start "robot k when k < robots" (`$(eval '$(var robots) > 2')` → `True`), nestable
//! (`$(env X $(var y))`), as in ROS 2 launch.

use std::collections::BTreeMap;
use std::path::PathBuf;

/// Why a substitution failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SubstError {
    /// `$(var NAME)` where no argument or `let` named NAME is in scope; holds the name.
    #[error("`$(var {0})`: no launch argument or `let` named `{0}`")]
    UnknownVar(String),
    /// `$(env NAME)` without a default, and NAME is not set; holds the name.
    #[error("`$(env {0})`: environment variable `{0}` is not set (give a default: `$(env {0} DEFAULT)`)")]
    UnsetEnv(String),
    /// A substitution kind other than var, env, optenv, dirname and eval, such as
    /// `find-pkg-share`; holds the kind.
    #[error(
        "`$({0} ...)` is not supported by egtqc launch (supported: var, env, optenv, dirname, \
         eval of an integer comparison)"
    )]
    Unsupported(String),
    /// A known kind with the wrong number of words, or `$()`; holds the kind and what it takes.
    #[error("`$({0})`: {1}")]
    BadArity(String, &'static str),
    /// A `$(` has no matching `)`.
    #[error("unterminated `$(`")]
    Unterminated,
    /// Substitutions nest deeper than [`MAX_NESTING`].
    #[error("substitutions nested deeper than {MAX_NESTING}")]
    TooDeep,
}

/// Deepest nesting of `$(...)` inside `$(...)`: expansion recurses once per level, and a few
/// kilobytes of `$(var $(var ...` overflowed the stack (found by review while fuzzing, issue
/// 17: the fuzzer's nesting mutation writes such text).
pub const MAX_NESTING: usize = 32;

/// Where environment values come from: the process, or a fixed map (tests).
#[derive(Debug, Clone, Default)]
pub enum EnvSource {
    /// The launcher's own environment.
    #[default]
    Process,
    /// Only these variables; every other one reads as unset.
    Map(BTreeMap<String, String>),
}

impl EnvSource {
    fn get(&self, name: &str) -> Option<String> {
        match self {
            EnvSource::Process => std::env::var(name).ok(),
            EnvSource::Map(map) => map.get(name).cloned(),
        }
    }
}

/// What substitutions see: launch configurations, the environment, the current file's folder.
#[derive(Debug, Clone, Default)]
pub struct Context {
    /// Launch arguments and `let` values in scope, read by `$(var NAME)`.
    pub vars: BTreeMap<String, String>,
    /// Read by `$(env ...)` and `$(optenv ...)`.
    pub env: EnvSource,
    /// Folder of the launch file being evaluated, the value of `$(dirname)`.
    pub dirname: PathBuf,
}

impl Context {
    /// True when `text` has something to substitute; such values are typed after
    /// substitution rather than by their YAML spelling.
    pub fn has_substitution(text: &str) -> bool {
        text.contains("$(")
    }

    /// Replaces every `$(...)` in `text`.
    pub fn substitute(&self, text: &str) -> Result<String, SubstError> {
        let chars: Vec<char> = text.chars().collect();
        let mut pos = 0;
        let mut out = String::new();
        while pos < chars.len() {
            if chars[pos] == '$' && chars.get(pos + 1) == Some(&'(') {
                let (value, next) = self.expand(&chars, pos + 2, 1)?;
                out.push_str(&value);
                pos = next;
            } else {
                out.push(chars[pos]);
                pos += 1;
            }
        }
        Ok(out)
    }

    /// Expands the substitution whose body starts at `start`; returns its value and the
    /// position after its `)`.
    fn expand(
        &self,
        chars: &[char],
        start: usize,
        depth: usize,
    ) -> Result<(String, usize), SubstError> {
        if depth > MAX_NESTING {
            return Err(SubstError::TooDeep);
        }
        let mut words: Vec<String> = Vec::new();
        let mut word = String::new();
        let mut in_word = false;
        let mut pos = start;
        loop {
            let Some(&c) = chars.get(pos) else {
                return Err(SubstError::Unterminated);
            };
            match c {
                ')' => {
                    if in_word {
                        words.push(word);
                    }
                    return Ok((self.evaluate(&words)?, pos + 1));
                }
                '$' if chars.get(pos + 1) == Some(&'(') => {
                    let (value, next) = self.expand(chars, pos + 2, depth + 1)?;
                    word.push_str(&value);
                    in_word = true;
                    pos = next;
                }
                '\'' | '"' => {
                    // A quoted word, so that a default may be empty or hold spaces (and an
                    // `eval` expression its operator); substitutions inside are expanded.
                    in_word = true;
                    pos += 1;
                    while let Some(&q) = chars.get(pos) {
                        if q == '$' && chars.get(pos + 1) == Some(&'(') {
                            let (value, next) = self.expand(chars, pos + 2, depth + 1)?;
                            word.push_str(&value);
                            pos = next;
                            continue;
                        }
                        pos += 1;
                        if q == c {
                            break;
                        }
                        word.push(q);
                    }
                }
                c if c.is_whitespace() => {
                    if in_word {
                        words.push(std::mem::take(&mut word));
                        in_word = false;
                    }
                    pos += 1;
                }
                c => {
                    word.push(c);
                    in_word = true;
                    pos += 1;
                }
            }
        }
    }

    fn evaluate(&self, words: &[String]) -> Result<String, SubstError> {
        let Some((kind, rest)) = words.split_first() else {
            return Err(SubstError::BadArity(String::new(), "empty substitution"));
        };
        match (kind.as_str(), rest) {
            ("var", [name]) => self
                .vars
                .get(name)
                .cloned()
                .ok_or_else(|| SubstError::UnknownVar(name.clone())),
            ("var", _) => Err(SubstError::BadArity(kind.clone(), "takes one name")),
            ("env", [name]) => self
                .env
                .get(name)
                .ok_or_else(|| SubstError::UnsetEnv(name.clone())),
            ("env" | "optenv", [name, default @ ..]) => {
                Ok(self.env.get(name).unwrap_or_else(|| default.join(" ")))
            }
            ("env" | "optenv", _) => Err(SubstError::BadArity(
                kind.clone(),
                "takes a name and an optional default",
            )),
            ("dirname", []) => Ok(self.dirname.display().to_string()),
            ("dirname", _) => Err(SubstError::BadArity(kind.clone(), "takes no argument")),
            ("eval", words) => compare(&words.join(" ")),
            (other, _) => Err(SubstError::Unsupported(other.to_string())),
        }
    }
}

/// `A OP B` with `OP` one of `<`, `<=`, `>`, `>=`, `==`, `!=` and `A`, `B` both integers, or
/// (for `==` and `!=`) both quoted strings without spaces (`'$(var record)' == ''`): `True`
/// or `False`, as Python's `eval` prints them (conditions read either case).
fn compare(expr: &str) -> Result<String, SubstError> {
    const WHAT: &str = "egtqc launch evaluates INTEGER OP INTEGER (<, <=, >, >=, ==, !=) and \
                        'STRING' OP 'STRING' (==, !=)";
    let bad = || SubstError::BadArity("eval".into(), WHAT);
    let [a, op, b] = expr.split_whitespace().collect::<Vec<_>>()[..] else {
        // An empty string on one side leaves no word for it: `'' == ''` splits in three, but
        // `'x' == ''` too; only a missing operator or operand lands here.
        return Err(bad());
    };
    let quoted = |t: &str| {
        let q = t.chars().next().filter(|c| *c == '\'' || *c == '"')?;
        (t.len() >= 2 && t.ends_with(q)).then(|| t[1..t.len() - 1].to_string())
    };
    let holds = match (quoted(a), quoted(b)) {
        (Some(a), Some(b)) => match op {
            "==" => a == b,
            "!=" => a != b,
            _ => return Err(bad()),
        },
        (None, None) => {
            let (a, b): (i64, i64) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
            match op {
                "<" => a < b,
                "<=" => a <= b,
                ">" => a > b,
                ">=" => a >= b,
                "==" => a == b,
                "!=" => a != b,
                _ => return Err(bad()),
            }
        }
        _ => return Err(bad()),
    };
    Ok(if holds { "True" } else { "False" }.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx() -> Context {
        Context {
            vars: [("task", "fetch:reach"), ("empty", ""), ("name", "HOME")]
                .into_iter()
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .collect(),
            env: EnvSource::Map(
                [("HOME".to_string(), "/home/u".to_string())]
                    .into_iter()
                    .collect(),
            ),
            dirname: PathBuf::from("/cfg"),
        }
    }

    #[test]
    fn substitutes() {
        let c = ctx();
        assert_eq!(c.substitute("plain").unwrap(), "plain");
        assert_eq!(
            c.substitute("--task $(var task)").unwrap(),
            "--task fetch:reach"
        );
        assert_eq!(c.substitute("[$(var empty)]").unwrap(), "[]");
        assert_eq!(c.substitute("$(env HOME)/x").unwrap(), "/home/u/x");
        assert_eq!(c.substitute("$(env NOPE /tmp)").unwrap(), "/tmp");
        assert_eq!(c.substitute("$(env NOPE 'a b')").unwrap(), "a b");
        assert_eq!(c.substitute("$(optenv NOPE)").unwrap(), "");
        assert_eq!(c.substitute("$(env $(var name))").unwrap(), "/home/u");
        assert_eq!(c.substitute("$(dirname)/p.yaml").unwrap(), "/cfg/p.yaml");
        assert_eq!(c.substitute("'$(var task)'").unwrap(), "'fetch:reach'");
    }

    #[test]
    fn evaluates_integer_comparisons() {
        let mut c = ctx();
        c.vars.insert("robots".into(), "3".into());
        for (text, want) in [
            ("$(eval '$(var robots) > 2')", "True"),
            ("$(eval '$(var robots) > 3')", "False"),
            ("$(eval \"1 <= $(var robots)\")", "True"),
            ("$(eval 4 == 4)", "True"),
            ("$(eval '-1 != -1')", "False"),
            ("$(eval \"'$(var empty)' == ''\")", "True"),
            ("$(eval \"'$(var task)' != ''\")", "True"),
            ("$(eval \"'$(var task)' == 'fetch:reach'\")", "True"),
        ] {
            assert_eq!(c.substitute(text).unwrap(), want, "{text}");
        }
        for text in [
            "$(eval)",
            "$(eval '2 +  1')",
            "$(eval 'a > 1')",
            "$(eval '1 > 2 > 3')",
        ] {
            assert!(
                matches!(c.substitute(text), Err(SubstError::BadArity(..))),
                "{text}"
            );
        }
    }

    #[test]
    fn errors() {
        let c = ctx();
        assert_eq!(
            c.substitute("$(var nope)"),
            Err(SubstError::UnknownVar("nope".into()))
        );
        assert_eq!(
            c.substitute("$(env NOPE)"),
            Err(SubstError::UnsetEnv("NOPE".into()))
        );
        assert!(matches!(
            c.substitute("$(find-pkg-share x)"),
            Err(SubstError::Unsupported(_))
        ));
        assert_eq!(c.substitute("$(var task"), Err(SubstError::Unterminated));
        // Found by review while fuzzing (issue 17): this overflowed the stack.
        let deep = "$(env ".repeat(100_000);
        assert_eq!(c.substitute(&deep), Err(SubstError::TooDeep));
        let nested = format!("{}HOME{}", "$(env ".repeat(32), ")".repeat(32));
        assert_eq!(
            c.substitute(&nested),
            Err(SubstError::UnsetEnv("/home/u".into()))
        );
        assert!(matches!(
            c.substitute("$(var a b)"),
            Err(SubstError::BadArity(..))
        ));
    }
}
