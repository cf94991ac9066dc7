//! Shell-like splitting of a node's `args:` text, and quoting for printing command lines.
//!
//! Splitting happens before substitution and a `$(...)` is one unit, so a substituted value
//! is never split again (as in `ros2 launch`): `--record $(var record)` stays two arguments
//! even when the directory name has spaces, or is empty.

/// Why an `args:` text cannot be split.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SplitError {
    /// A `'` or `"` is never closed.
    #[error("unterminated quote")]
    UnterminatedQuote,
    /// A `$(` has no matching `)`.
    #[error("unterminated `$(`")]
    UnterminatedSubstitution,
    /// The text ends in an unquoted `\`, which has nothing left to escape.
    #[error("trailing backslash")]
    TrailingBackslash,
}

/// Splits on unquoted whitespace; `'...'` is literal, `"..."` allows `\"`, `\\` and `\$`,
/// a backslash outside quotes escapes the next character.
pub fn split(text: &str) -> Result<Vec<String>, SplitError> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut in_word = false;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            c if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            '\'' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('\'') => break,
                        Some(c) => word.push(c),
                        None => return Err(SplitError::UnterminatedQuote),
                    }
                }
            }
            '"' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => match chars.next() {
                            Some(e @ ('"' | '\\' | '$')) => word.push(e),
                            Some(other) => {
                                word.push('\\');
                                word.push(other);
                            }
                            None => return Err(SplitError::UnterminatedQuote),
                        },
                        Some('$') if chars.peek() == Some(&'(') => {
                            copy_substitution(&mut chars, &mut word)?
                        }
                        Some(c) => word.push(c),
                        None => return Err(SplitError::UnterminatedQuote),
                    }
                }
            }
            '\\' => {
                in_word = true;
                word.push(chars.next().ok_or(SplitError::TrailingBackslash)?);
            }
            '$' if chars.peek() == Some(&'(') => {
                in_word = true;
                copy_substitution(&mut chars, &mut word)?;
            }
            c => {
                in_word = true;
                word.push(c);
            }
        }
    }
    if in_word {
        words.push(word);
    }
    Ok(words)
}

/// Copies `$(...)` (after the `$`) verbatim, nested parentheses included.
fn copy_substitution(
    chars: &mut std::iter::Peekable<std::str::Chars<'_>>,
    word: &mut String,
) -> Result<(), SplitError> {
    word.push('$');
    let mut depth = 0usize;
    for c in chars.by_ref() {
        word.push(c);
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    return Ok(());
                }
            }
            _ => {}
        }
    }
    Err(SplitError::UnterminatedSubstitution)
}

/// Quotes a word for a POSIX shell, leaving plain words as they are.
pub fn quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_@%+=:,./-".contains(c));
    if plain {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

/// A command line that a POSIX shell splits back into `words`.
pub fn join<S: AsRef<str>>(words: &[S]) -> String {
    words
        .iter()
        .map(|w| quote(w.as_ref()))
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_like_a_shell() {
        assert_eq!(
            split(r#"--task fetch:reach  'a b' "c \"d\"" e\ f --x="1 2""#).unwrap(),
            vec!["--task", "fetch:reach", "a b", "c \"d\"", "e f", "--x=1 2"]
        );
        assert_eq!(split("").unwrap(), Vec::<String>::new());
        assert_eq!(split("''").unwrap(), vec![""]);
    }

    #[test]
    fn substitutions_are_one_unit() {
        assert_eq!(
            split("--record $(env HOME /tmp x) $(var a)b").unwrap(),
            vec!["--record", "$(env HOME /tmp x)", "$(var a)b"]
        );
        assert_eq!(
            split("\"$(env X $(var y))\"").unwrap(),
            vec!["$(env X $(var y))"]
        );
    }

    #[test]
    fn reports_errors() {
        assert_eq!(split("'abc"), Err(SplitError::UnterminatedQuote));
        assert_eq!(split("$(var a"), Err(SplitError::UnterminatedSubstitution));
        assert_eq!(split("a\\"), Err(SplitError::TrailingBackslash));
    }

    #[test]
    fn quote_round_trips_through_split() {
        let words = ["plain", "a b", "it's", "", "-p", "a:=[1.0, 2.0]", "x\"y"];
        assert_eq!(split(&join(&words)).unwrap(), words);
        assert_eq!(quote("plain"), "plain");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }
}
