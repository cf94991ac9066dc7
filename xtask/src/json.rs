//! A tiny JSON reader/writer, enough for the small objects the egtqc CLI and
//! the benchmark scripts print. Leniently accepts `NaN`/`Infinity` (as
//! Python's `json.dumps` emits them); non-finite numbers are written as `null`.

use std::fmt;

#[derive(Debug, Clone, PartialEq)]
pub enum Json {
    Null,
    Bool(bool),
    Number(f64),
    String(String),
    Array(Vec<Json>),
    /// Keys in document order.
    Object(Vec<(String, Json)>),
}

impl Json {
    pub fn parse(text: &str) -> Result<Json, String> {
        let mut p = Parser {
            s: text.as_bytes(),
            i: 0,
        };
        p.ws();
        let v = p.value()?;
        p.ws();
        if p.i != p.s.len() {
            return Err(p.err("trailing characters"));
        }
        Ok(v)
    }

    pub fn get(&self, key: &str) -> Option<&Json> {
        match self {
            Json::Object(fields) => fields.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Json::Number(n) => Some(*n),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            Json::String(s) => Some(s),
            _ => None,
        }
    }

    /// Numeric field `key`, if present and a number.
    pub fn num(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(Json::as_f64)
    }

    /// Field `key` as display text: strings unquoted, other values as JSON.
    pub fn text(&self, key: &str) -> Option<String> {
        self.get(key)
            .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_string))
    }

    pub fn fields(&self) -> &[(String, Json)] {
        match self {
            Json::Object(fields) => fields,
            _ => &[],
        }
    }
}

/// Finds the JSON object in a command's stdout: the whole output, or else the
/// last line that is a JSON object (tolerates log lines printed before it).
pub fn extract_object(stdout: &str) -> Result<Json, String> {
    if let Ok(v @ Json::Object(_)) = Json::parse(stdout.trim()) {
        return Ok(v);
    }
    for line in stdout.lines().rev() {
        let line = line.trim();
        if line.starts_with('{') {
            if let Ok(v @ Json::Object(_)) = Json::parse(line) {
                return Ok(v);
            }
        }
    }
    let shown: String = stdout.trim().chars().take(400).collect();
    Err(format!("expected a JSON object on stdout, got: {shown:?}"))
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn err(&self, what: &str) -> String {
        format!("invalid JSON at byte {}: {what}", self.i)
    }

    fn ws(&mut self) {
        while matches!(self.s.get(self.i), Some(b' ' | b'\t' | b'\n' | b'\r')) {
            self.i += 1;
        }
    }

    fn eat(&mut self, lit: &str) -> bool {
        if self.s[self.i..].starts_with(lit.as_bytes()) {
            self.i += lit.len();
            true
        } else {
            false
        }
    }

    fn value(&mut self) -> Result<Json, String> {
        match self.s.get(self.i) {
            None => Err(self.err("unexpected end")),
            Some(b'{') => self.object(),
            Some(b'[') => self.array(),
            Some(b'"') => self.string().map(Json::String),
            Some(b't') if self.eat("true") => Ok(Json::Bool(true)),
            Some(b'f') if self.eat("false") => Ok(Json::Bool(false)),
            Some(b'n') if self.eat("null") => Ok(Json::Null),
            Some(b'N') if self.eat("NaN") => Ok(Json::Number(f64::NAN)),
            Some(b'I') if self.eat("Infinity") => Ok(Json::Number(f64::INFINITY)),
            Some(b'-') if self.eat("-Infinity") => Ok(Json::Number(f64::NEG_INFINITY)),
            Some(b'-' | b'0'..=b'9') => self.number(),
            Some(_) => Err(self.err("unexpected character")),
        }
    }

    fn object(&mut self) -> Result<Json, String> {
        self.i += 1;
        let mut fields = Vec::new();
        self.ws();
        if self.eat("}") {
            return Ok(Json::Object(fields));
        }
        loop {
            self.ws();
            if self.s.get(self.i) != Some(&b'"') {
                return Err(self.err("expected a string key"));
            }
            let key = self.string()?;
            self.ws();
            if !self.eat(":") {
                return Err(self.err("expected ':'"));
            }
            self.ws();
            let v = self.value()?;
            fields.push((key, v));
            self.ws();
            if self.eat(",") {
                continue;
            }
            if self.eat("}") {
                return Ok(Json::Object(fields));
            }
            return Err(self.err("expected ',' or '}'"));
        }
    }

    fn array(&mut self) -> Result<Json, String> {
        self.i += 1;
        let mut items = Vec::new();
        self.ws();
        if self.eat("]") {
            return Ok(Json::Array(items));
        }
        loop {
            self.ws();
            items.push(self.value()?);
            self.ws();
            if self.eat(",") {
                continue;
            }
            if self.eat("]") {
                return Ok(Json::Array(items));
            }
            return Err(self.err("expected ',' or ']'"));
        }
    }

    fn number(&mut self) -> Result<Json, String> {
        let start = self.i;
        while matches!(
            self.s.get(self.i),
            Some(b'-' | b'+' | b'.' | b'e' | b'E' | b'0'..=b'9')
        ) {
            self.i += 1;
        }
        let text = std::str::from_utf8(&self.s[start..self.i]).expect("ASCII");
        text.parse::<f64>()
            .map(Json::Number)
            .map_err(|_| format!("invalid JSON number `{text}` at byte {start}"))
    }

    fn hex4(&mut self) -> Result<u32, String> {
        let digits = self
            .s
            .get(self.i..self.i + 4)
            .and_then(|d| std::str::from_utf8(d).ok())
            .and_then(|d| u32::from_str_radix(d, 16).ok())
            .ok_or_else(|| self.err("bad \\u escape"))?;
        self.i += 4;
        Ok(digits)
    }

    fn string(&mut self) -> Result<String, String> {
        self.i += 1; // opening quote
        let mut out: Vec<u8> = Vec::new();
        loop {
            let Some(&b) = self.s.get(self.i) else {
                return Err(self.err("unterminated string"));
            };
            self.i += 1;
            match b {
                b'"' => break,
                b'\\' => {
                    let Some(&e) = self.s.get(self.i) else {
                        return Err(self.err("unterminated escape"));
                    };
                    self.i += 1;
                    let ch = match e {
                        b'"' => '"',
                        b'\\' => '\\',
                        b'/' => '/',
                        b'b' => '\u{8}',
                        b'f' => '\u{c}',
                        b'n' => '\n',
                        b'r' => '\r',
                        b't' => '\t',
                        b'u' => {
                            let hi = self.hex4()?;
                            let code = if (0xD800..0xDC00).contains(&hi) && self.eat("\\u") {
                                let lo = self.hex4()?;
                                0x10000 + ((hi - 0xD800) << 10) + (lo.wrapping_sub(0xDC00) & 0x3FF)
                            } else {
                                hi
                            };
                            char::from_u32(code).unwrap_or('\u{FFFD}')
                        }
                        _ => return Err(self.err("unknown escape")),
                    };
                    let mut buf = [0u8; 4];
                    out.extend_from_slice(ch.encode_utf8(&mut buf).as_bytes());
                }
                _ => out.push(b),
            }
        }
        String::from_utf8(out).map_err(|_| self.err("string is not UTF-8"))
    }
}

fn write_str(f: &mut fmt::Formatter<'_>, s: &str) -> fmt::Result {
    f.write_str("\"")?;
    for ch in s.chars() {
        match ch {
            '"' => f.write_str("\\\"")?,
            '\\' => f.write_str("\\\\")?,
            '\n' => f.write_str("\\n")?,
            '\r' => f.write_str("\\r")?,
            '\t' => f.write_str("\\t")?,
            c if (c as u32) < 0x20 => write!(f, "\\u{:04x}", c as u32)?,
            c => write!(f, "{c}")?,
        }
    }
    f.write_str("\"")
}

impl fmt::Display for Json {
    /// Compact JSON; `{:#}` pretty-prints with two-space indentation.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn go(v: &Json, f: &mut fmt::Formatter<'_>, pretty: bool, depth: usize) -> fmt::Result {
            let nl = |f: &mut fmt::Formatter<'_>, d: usize| -> fmt::Result {
                if pretty {
                    write!(f, "\n{:width$}", "", width = 2 * d)?;
                }
                Ok(())
            };
            match v {
                Json::Null => f.write_str("null"),
                Json::Bool(b) => write!(f, "{b}"),
                Json::Number(n) if n.is_finite() => write!(f, "{n}"),
                Json::Number(_) => f.write_str("null"),
                Json::String(s) => write_str(f, s),
                Json::Array(items) if items.is_empty() => f.write_str("[]"),
                Json::Array(items) => {
                    f.write_str("[")?;
                    for (i, item) in items.iter().enumerate() {
                        if i > 0 {
                            f.write_str(",")?;
                        }
                        nl(f, depth + 1)?;
                        go(item, f, pretty, depth + 1)?;
                    }
                    nl(f, depth)?;
                    f.write_str("]")
                }
                Json::Object(fields) if fields.is_empty() => f.write_str("{}"),
                Json::Object(fields) => {
                    f.write_str("{")?;
                    for (i, (k, item)) in fields.iter().enumerate() {
                        if i > 0 {
                            f.write_str(",")?;
                        }
                        nl(f, depth + 1)?;
                        write_str(f, k)?;
                        f.write_str(if pretty { ": " } else { ":" })?;
                        go(item, f, pretty, depth + 1)?;
                    }
                    nl(f, depth)?;
                    f.write_str("}")
                }
            }
        }
        go(self, f, f.alternate(), 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_nested_values() {
        let v = Json::parse(
            r#" {"a": 1.5, "b": [true, false, null], "c": {"d": "x\"y\u00e9\n"}, "e": -2e-3} "#,
        )
        .unwrap();
        assert_eq!(v.num("a"), Some(1.5));
        assert_eq!(
            v.get("b"),
            Some(&Json::Array(vec![
                Json::Bool(true),
                Json::Bool(false),
                Json::Null
            ]))
        );
        assert_eq!(
            v.get("c").and_then(|c| c.get("d")).and_then(Json::as_str),
            Some("x\"y\u{e9}\n")
        );
        assert_eq!(v.num("e"), Some(-0.002));
        assert_eq!(v.num("missing"), None);
    }

    #[test]
    fn accepts_python_non_finite() {
        let v = Json::parse(r#"{"a": NaN, "b": -Infinity, "c": Infinity}"#).unwrap();
        assert!(v.num("a").unwrap().is_nan());
        assert_eq!(v.num("b"), Some(f64::NEG_INFINITY));
        assert_eq!(v.to_string(), r#"{"a":null,"b":null,"c":null}"#);
    }

    #[test]
    fn surrogate_pairs_decode() {
        let v = Json::parse(r#""\ud83d\ude00""#).unwrap();
        assert_eq!(v.as_str(), Some("\u{1F600}"));
    }

    #[test]
    fn rejects_garbage() {
        assert!(Json::parse("{").is_err());
        assert!(Json::parse(r#"{"a" 1}"#).is_err());
        assert!(Json::parse(r#"{"a": 1} x"#).is_err());
        assert!(Json::parse("").is_err());
        assert!(Json::parse(r#""unterminated"#).is_err());
    }

    #[test]
    fn round_trips() {
        let text = r#"{"s":"a\\b\"c\n","n":[1,2.5,-3],"o":{},"l":[]}"#;
        let v = Json::parse(text).unwrap();
        assert_eq!(v.to_string(), text);
        let pretty = format!("{v:#}");
        assert!(pretty.contains("\n  \"n\": [\n    1,"));
        assert_eq!(Json::parse(&pretty).unwrap(), v);
    }

    #[test]
    fn extracts_object_after_log_lines() {
        let out = "warming up...\nINFO done\n{\"updates_per_s\": 812.5, \"peak_rss_mb\": 95}\n";
        let v = extract_object(out).unwrap();
        assert_eq!(v.num("updates_per_s"), Some(812.5));
        let whole = "{\n  \"updates_per_s\": 1\n}\n";
        assert_eq!(
            extract_object(whole).unwrap().num("updates_per_s"),
            Some(1.0)
        );
        assert!(extract_object("no json here").is_err());
    }
}
