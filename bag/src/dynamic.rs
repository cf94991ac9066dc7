//! Decoding any `ros2msg` schema at run time: parse the schema text (main definition, then
//! `====` / `MSG: pkg/Name` sections for its dependencies) into field lists, then walk a CDR
//! payload with them into a [`Value`] tree (printable as JSON).
//!
//! CDR alignment is relative to the body after the 4-byte encapsulation header: each
//! primitive aligns to its size (8 for 64-bit types), lengths are `uint32`, strings carry a
//! trailing NUL, and a struct with no fields holds rosidl's one placeholder byte.

use super::cdr::{self, Endianness};
use super::error::{BagError, Result};
use egtqc_msgs::{parse_fields, Field};
use std::collections::HashMap;

/// A decoded value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `bool`.
    Bool(bool),
    /// Signed integers (`int8` … `int64`).
    Int(i64),
    /// Unsigned integers (`uint8` … `uint64`, `byte`, `char`).
    UInt(u64),
    /// `float32` / `float64`.
    Float(f64),
    /// `string` / `wstring`.
    String(String),
    /// Fixed arrays and sequences.
    Array(Vec<Value>),
    /// A nested message: its fields in schema order.
    Struct(Vec<(String, Value)>),
}

impl Value {
    /// A field of a struct.
    pub fn get(&self, name: &str) -> Option<&Value> {
        match self {
            Self::Struct(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
            _ => None,
        }
    }

    /// A number as `f64` (integers converted, possibly rounding beyond 2^53).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Self::Float(x) => Some(x),
            Self::Int(x) => Some(x as f64),
            Self::UInt(x) => Some(x as f64),
            _ => None,
        }
    }

    /// JSON; non-finite floats become the strings `"NaN"`, `"Infinity"`, `"-Infinity"`.
    pub fn to_json(&self) -> serde_json::Value {
        use serde_json::Value as J;
        match self {
            Self::Bool(b) => J::Bool(*b),
            Self::Int(i) => J::from(*i),
            Self::UInt(u) => J::from(*u),
            Self::Float(x) => serde_json::Number::from_f64(*x).map_or_else(
                || {
                    J::String(if x.is_nan() {
                        "NaN".into()
                    } else if *x > 0.0 {
                        "Infinity".into()
                    } else {
                        "-Infinity".into()
                    })
                },
                J::Number,
            ),
            Self::String(s) => J::String(s.clone()),
            Self::Array(items) => J::Array(items.iter().map(Value::to_json).collect()),
            Self::Struct(fields) => J::Object(
                fields
                    .iter()
                    .map(|(k, v)| (k.clone(), v.to_json()))
                    .collect(),
            ),
        }
    }
}

/// `pkg/msg/Name`, `pkg/srv/Name_Request` or `pkg/Name` → `pkg/Name`, the key schema sections
/// use.
fn key(type_name: &str) -> String {
    let mut parts = type_name.split('/');
    let first = parts.next().unwrap_or("");
    let last = parts.next_back().unwrap_or(first);
    format!("{first}/{last}")
}

/// Parsed schema of one root type and all its dependencies.
#[derive(Debug, Clone)]
pub struct MsgSchema {
    root: String,
    types: HashMap<String, Vec<Field>>,
}

impl MsgSchema {
    /// Parses `text`, the `ros2msg` schema of `type_name`.
    ///
    /// # Errors
    /// [`BagError::Schema`] for a line that is not a field; [`BagError::Decode`] when a field
    /// names a type the text does not define.
    pub fn parse(type_name: &str, text: &str) -> Result<Self> {
        if let Some(event) = service_event_schema(type_name, text) {
            return Self::parse(type_name, &event);
        }
        let mut types = HashMap::new();
        let mut current = type_name.to_string();
        let mut body = String::new();
        let mut flush = |name: &str, body: &str| -> Result<()> {
            let fields = parse_fields(name, body).map_err(|source| BagError::Schema {
                type_name: name.to_string(),
                source,
            })?;
            types.insert(key(name), fields);
            Ok(())
        };
        let mut lines = text.lines();
        while let Some(line) = lines.next() {
            if line.len() >= 3 && line.trim_end().chars().all(|c| c == '=') {
                flush(&current, &body)?;
                body.clear();
                // The section header follows the separator.
                for next in lines.by_ref() {
                    if let Some(name) = next.trim().strip_prefix("MSG:") {
                        let name = name.trim();
                        // `pkg/Name` → `pkg/msg/Name`, so unqualified fields resolve to pkg.
                        current = match name.split_once('/') {
                            Some((pkg, rest)) if !rest.contains('/') => {
                                format!("{pkg}/msg/{rest}")
                            }
                            _ => name.to_string(),
                        };
                        break;
                    }
                }
                continue;
            }
            body.push_str(line);
            body.push('\n');
        }
        flush(&current, &body)?;
        let schema = Self {
            root: key(type_name),
            types,
        };
        schema.check(&schema.root, 0)?;
        Ok(schema)
    }

    /// Checks that every type reachable from `name` is defined and nests at most 64 deep.
    ///
    /// Each type is walked once (its height memoised): a schema whose types each use the
    /// next one twice would otherwise take 2^depth steps.
    fn check(&self, name: &str, depth: usize) -> Result<()> {
        self.height(name, depth, &mut HashMap::new()).map(drop)
    }

    /// The nesting height below `name` (0 for a type of primitives), reached at `depth`;
    /// `memo` holds the types done (`Some`) and those on the current path (`None`).
    fn height(
        &self,
        name: &str,
        depth: usize,
        memo: &mut HashMap<String, Option<usize>>,
    ) -> Result<usize> {
        let too_deep = || self.error(format!("type nesting deeper than 64 at `{name}`"));
        match memo.get(name) {
            Some(Some(h)) if depth + h <= 64 => return Ok(*h),
            // Deeper than allowed through this path, or a type that contains itself.
            Some(_) => return Err(too_deep()),
            None => {}
        }
        let fields = self.fields(name)?;
        if depth > 64 {
            return Err(too_deep());
        }
        memo.insert(name.to_string(), None);
        let mut height = 0;
        for f in fields {
            if !f.ty.is_primitive() {
                height = height.max(1 + self.height(&key(&f.ty.base), depth + 1, memo)?);
            }
        }
        memo.insert(name.to_string(), Some(height));
        Ok(height)
    }

    fn fields(&self, name: &str) -> Result<&Vec<Field>> {
        self.types
            .get(name)
            .ok_or_else(|| self.error(format!("schema defines no type `{name}`")))
    }

    fn error(&self, message: String) -> BagError {
        BagError::Decode {
            type_name: self.root.clone(),
            message,
        }
    }

    /// Decodes one payload (encapsulation header + body) of the root type.
    ///
    /// # Errors
    /// [`BagError::Encapsulation`] for a bad header, [`BagError::Decode`] for a body that ends
    /// early, holds invalid lengths, or has bytes left over (beyond padding).
    pub fn decode(&self, payload: &[u8]) -> Result<Value> {
        let (order, body) = cdr::split(payload)?;
        let mut cur = Cursor {
            buf: body,
            pos: 0,
            order,
            values: value_budget(body.len()),
        };
        let value = self
            .decode_struct(&self.root, &mut cur)
            .map_err(|message| self.error(message))?;
        // Writers pad the body to 4 bytes at most; more left over means the schema does not
        // describe these bytes.
        if cur.remaining() > 3 {
            return Err(self.error(format!(
                "{} bytes left after the last field",
                cur.remaining()
            )));
        }
        Ok(value)
    }

    fn decode_struct(&self, name: &str, cur: &mut Cursor) -> std::result::Result<Value, String> {
        cur.count_value()?;
        let fields = self
            .types
            .get(name)
            .ok_or_else(|| format!("no type `{name}`"))?;
        if fields.is_empty() {
            // rosidl's placeholder member, under the name rosidl gives it.
            let byte = cur.bytes(1, 1)?[0];
            return Ok(Value::Struct(vec![(
                "structure_needs_at_least_one_member".into(),
                Value::UInt(u64::from(byte)),
            )]));
        }
        let mut out = Vec::with_capacity(fields.len());
        for f in fields {
            let value = match f.ty.array {
                None => self.decode_one(&f.ty.base, cur)?,
                Some(len) => {
                    let n = match len {
                        Some(n) => n,
                        None => cur.u32()? as usize,
                    };
                    // Every element takes at least one byte: reject lengths past the end.
                    if n > cur.remaining() {
                        return Err(format!(
                            "`{}` claims {n} elements with {} bytes left",
                            f.name,
                            cur.remaining()
                        ));
                    }
                    cur.count_value()?;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.decode_one(&f.ty.base, cur)?);
                    }
                    Value::Array(items)
                }
            };
            out.push((f.name.clone(), value));
        }
        Ok(Value::Struct(out))
    }

    fn decode_one(&self, base: &str, cur: &mut Cursor) -> std::result::Result<Value, String> {
        if !is_struct(base) {
            cur.count_value()?;
        }
        Ok(match base {
            "bool" => Value::Bool(cur.bytes(1, 1)?[0] != 0),
            "byte" | "char" | "uint8" => Value::UInt(u64::from(cur.bytes(1, 1)?[0])),
            "int8" => Value::Int(i64::from(cur.bytes(1, 1)?[0] as i8)),
            "uint16" => Value::UInt(u64::from(u16::from_be_bytes(cur.fixed::<2>()?))),
            "int16" => Value::Int(i64::from(i16::from_be_bytes(cur.fixed::<2>()?))),
            "uint32" => Value::UInt(u64::from(u32::from_be_bytes(cur.fixed::<4>()?))),
            "int32" => Value::Int(i64::from(i32::from_be_bytes(cur.fixed::<4>()?))),
            "uint64" => Value::UInt(u64::from_be_bytes(cur.fixed::<8>()?)),
            "int64" => Value::Int(i64::from_be_bytes(cur.fixed::<8>()?)),
            "float32" => {
                let x = f32::from_be_bytes(cur.fixed::<4>()?);
                // Through the shortest f32 text, so 0.1f32 prints as 0.1, not 0.10000000149.
                Value::Float(x.to_string().parse::<f64>().unwrap_or(f64::from(x)))
            }
            "float64" => Value::Float(f64::from_be_bytes(cur.fixed::<8>()?)),
            "string" => {
                let n = cur.u32()? as usize;
                let bytes = cur.bytes(n, 1)?;
                let text = bytes.strip_suffix(&[0]).unwrap_or(bytes);
                Value::String(String::from_utf8_lossy(text).into_owned())
            }
            "wstring" => {
                let n = cur.u32()? as usize;
                let mut units = Vec::with_capacity(n.min(cur.remaining()));
                for _ in 0..n {
                    units.push(u16::from_be_bytes(cur.fixed::<2>()?));
                }
                if units.last() == Some(&0) {
                    units.pop();
                }
                Value::String(String::from_utf16_lossy(&units))
            }
            nested => self.decode_struct(&key(nested), cur)?,
        })
    }
}

/// `service_msgs/msg/ServiceEventInfo` (constants dropped), which event types embed.
const SERVICE_EVENT_INFO: &str =
    "uint8 event_type\nbuiltin_interfaces/Time stamp\nchar[16] client_gid\nint64 sequence_number\n";

/// rosbag2 Jazzy stores the `.srv` text (request `---` response) as the schema of a service
/// event topic (`pkg/srv/Name_Event`) instead of the event type itself; this rebuilds the
/// event's real definition around the two halves, as rosidl generates it.
fn service_event_schema(type_name: &str, text: &str) -> Option<String> {
    let service = type_name.strip_suffix("_Event")?;
    if !service.contains("/srv/") || text.contains("\nMSG: ") {
        return None;
    }
    let mut lines = text.lines();
    let request: Vec<&str> = lines.by_ref().take_while(|l| l.trim() != "---").collect();
    let response: Vec<&str> = lines.collect();
    if request.len() == text.lines().count() {
        return None; // no separator: a real event definition
    }
    let short = service.rsplit('/').next()?;
    let pkg = service.split('/').next()?;
    let sep = "=".repeat(80);
    Some(format!(
        "service_msgs/ServiceEventInfo info\n{short}_Request[<=1] request\n\
         {short}_Response[<=1] response\n\
         {sep}\nMSG: service_msgs/ServiceEventInfo\n{SERVICE_EVENT_INFO}\
         {sep}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
         {sep}\nMSG: {pkg}/{short}_Request\n{}\n\
         {sep}\nMSG: {pkg}/{short}_Response\n{}\n",
        request.join("\n"),
        response.join("\n")
    ))
}

/// Whether `base` names a nested message rather than a primitive (which `decode_one` reads).
fn is_struct(base: &str) -> bool {
    !matches!(
        base,
        "bool"
            | "byte"
            | "char"
            | "uint8"
            | "int8"
            | "uint16"
            | "int16"
            | "uint32"
            | "int32"
            | "uint64"
            | "int64"
            | "float32"
            | "float64"
            | "string"
            | "wstring"
    )
}

/// How many values a body of `len` bytes may decode into. Every primitive takes at least one
/// byte, and above it sit at most 64 nested types and as many arrays, so a real payload
/// decodes into fewer than 130 values per byte. Only empty fixed arrays (`T[0]`) take no
/// byte at all: a schema nesting them (or arrays of structs made of them) lets each level
/// multiply the count for free, and a few bytes could ask for billions of values. The bound
/// stops that, and leaves 4096 values of room for the rare real schema with such arrays.
fn value_budget(len: usize) -> usize {
    len.saturating_add(1)
        .saturating_mul(130)
        .saturating_add(4096)
}

struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    order: Endianness,
    /// Values this payload may still decode into (see [`value_budget`]).
    values: usize,
}

impl Cursor<'_> {
    fn count_value(&mut self) -> std::result::Result<(), String> {
        match self.values.checked_sub(1) {
            Some(left) => {
                self.values = left;
                Ok(())
            }
            None => Err(format!(
                "the schema expands {} bytes into more than {} values",
                self.buf.len(),
                value_budget(self.buf.len())
            )),
        }
    }

    fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    /// `n` bytes at the next multiple of `align`.
    fn bytes(&mut self, n: usize, align: usize) -> std::result::Result<&[u8], String> {
        let start = self.pos.next_multiple_of(align);
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                format!(
                    "payload ends at {} bytes, needed {n} more at {start}",
                    self.buf.len()
                )
            })?;
        self.pos = end;
        Ok(&self.buf[start..end])
    }

    /// A primitive of N bytes, aligned to N, returned big-endian so one conversion suffices.
    fn fixed<const N: usize>(&mut self) -> std::result::Result<[u8; N], String> {
        let order = self.order;
        let mut out = [0u8; N];
        out.copy_from_slice(self.bytes(N, N)?);
        if order == Endianness::Little {
            out.reverse();
        }
        Ok(out)
    }

    fn u32(&mut self) -> std::result::Result<u32, String> {
        Ok(u32::from_be_bytes(self.fixed::<4>()?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, RosType, Time};

    #[test]
    fn decodes_nested_sequences_like_serde() {
        let msg = DiagnosticArray {
            header: Header::new(Time { sec: 1, nanosec: 2 }, "base"),
            status: vec![DiagnosticStatus {
                level: 2,
                name: "n".into(),
                message: "m".into(),
                hardware_id: "h".into(),
                values: vec![KeyValue::new("k", 4.5)],
            }],
        };
        let text = egtqc_msgs::schema_text(DiagnosticArray::TYPE_NAME).unwrap();
        let schema = MsgSchema::parse(DiagnosticArray::TYPE_NAME, &text).unwrap();
        let v = schema.decode(&cdr::encode(&msg).unwrap()).unwrap();
        assert_eq!(
            v.to_json(),
            serde_json::json!({
                "header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "base"},
                "status": [{"level": 2, "name": "n", "message": "m", "hardware_id": "h",
                            "values": [{"key": "k", "value": "4.5"}]}]
            })
        );
    }

    /// Found by review while fuzzing (issue 17): each type using the next one twice made the
    /// schema check take 2^depth steps; it now walks each type once.
    #[test]
    fn schema_check_is_linear_in_the_types() {
        let mut text = String::from("p/T1 a\np/T1 b\n");
        for i in 1..60 {
            text.push_str(&format!("===\nMSG: p/T{i}\np/T{0} a\np/T{0} b\n", i + 1));
        }
        text.push_str("===\nMSG: p/T60\nuint8 x\n");
        let start = std::time::Instant::now();
        let schema = MsgSchema::parse("p/msg/T0", &text).unwrap();
        assert!(start.elapsed().as_secs() < 5, "{:?}", start.elapsed());
        assert!(schema.types.len() == 61);
        // Deeper than 64 through any path is still refused, and so is a type containing itself.
        let mut deep = String::from("p/T1 a\n");
        for i in 1..70 {
            deep.push_str(&format!("===\nMSG: p/T{i}\np/T{} a\n", i + 1));
        }
        deep.push_str("===\nMSG: p/T70\nuint8 x\n");
        assert!(MsgSchema::parse("p/msg/T0", &deep).is_err());
        assert!(MsgSchema::parse("p/msg/T", "p/T t\n").is_err());
    }

    /// Found by review while fuzzing (issue 17): empty fixed arrays take no bytes, so arrays of
    /// structs of them multiplied the decoded values without bound — this 1 KiB payload asked
    /// for 10^9 values (~40 GB). It is now a typed error.
    #[test]
    fn zero_byte_elements_cannot_multiply_values() {
        let text = "p/A[1000] a\n===\nMSG: p/A\np/B[1000] b\n===\nMSG: p/B\n\
                    p/C[1000] c\n===\nMSG: p/C\nfloat64[0] x\n";
        let schema = MsgSchema::parse("p/msg/T", text).unwrap();
        let mut payload = vec![0, 1, 0, 0];
        payload.extend([0u8; 1000]);
        let err = schema.decode(&payload).unwrap_err().to_string();
        assert!(err.contains("values"), "{err}");
        // A real payload with an empty fixed array still decodes.
        let ok = MsgSchema::parse("p/msg/T", "float64[0] x\nuint8 y\n").unwrap();
        let v = ok.decode(&[0, 1, 0, 0, 7]).unwrap();
        assert_eq!(v.get("y"), Some(&Value::UInt(7)));
        assert_eq!(v.get("x"), Some(&Value::Array(vec![])));
    }

    #[test]
    fn empty_structs_fixed_arrays_and_truncation() {
        let text = "Empty e\nfloat64[2] xs\n================\nMSG: p/Empty\nint8 C=1\n";
        let schema = MsgSchema::parse("p/msg/T", text).unwrap();
        // placeholder byte, pad to 8, two float64
        let mut payload = vec![0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        payload.extend(1.5f64.to_le_bytes());
        payload.extend((-2.0f64).to_le_bytes());
        let v = schema.decode(&payload).unwrap();
        assert_eq!(
            v.get("e"),
            Some(&Value::Struct(vec![(
                "structure_needs_at_least_one_member".into(),
                Value::UInt(0)
            )]))
        );
        assert_eq!(
            v.get("xs"),
            Some(&Value::Array(vec![Value::Float(1.5), Value::Float(-2.0)]))
        );
        assert!(matches!(
            schema.decode(&payload[..payload.len() - 1]),
            Err(BagError::Decode { .. })
        ));
        assert!(matches!(
            MsgSchema::parse("p/msg/T", "Missing m\n"),
            Err(BagError::Decode { .. })
        ));
    }
}
