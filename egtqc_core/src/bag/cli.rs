//! The `egtqc bag` subcommands' bodies, kept in the library so the binary only dispatches.

use super::error::Result;
use super::{BagInfo, BagReader, BagWarning, MsgSchema};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// `egtqc bag info`: the table, or one JSON object.
///
/// # Errors
/// The bag cannot be opened (see [`BagReader::open`]).
pub fn info(path: &Path, json: bool) -> Result<String> {
    let reader = BagReader::open(path)?;
    let info = BagInfo::from_reader(&reader, &path.display().to_string());
    Ok(if json {
        serde_json::to_string_pretty(&info).unwrap_or_default() + "\n"
    } else {
        info.to_string()
    })
}

/// `egtqc bag echo`: one JSON line per message (`topic`, `log_time`, `type`, `message`), in
/// log-time order, at most `limit`. Returns the warnings met, for the caller to log.
///
/// # Errors
/// The bag cannot be opened, a schema does not parse, a message does not decode, or `out`
/// fails.
pub fn echo(
    path: &Path,
    topics: &[String],
    limit: Option<usize>,
    out: &mut dyn Write,
) -> Result<Vec<BagWarning>> {
    let reader = BagReader::open(path)?;
    let topics: Vec<&str> = topics.iter().map(String::as_str).collect();
    let messages = reader.messages(&topics);
    let mut warnings = reader.warnings().to_vec();
    warnings.extend_from_slice(messages.warnings());
    let mut schemas: HashMap<u16, MsgSchema> = HashMap::new();
    for m in messages.take(limit.unwrap_or(usize::MAX)) {
        let schema = match schemas.entry(m.topic.channel_id) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(reader.schema(&m.topic)?),
        };
        let line = serde_json::json!({
            "topic": m.topic.name,
            "log_time": m.log_time,
            "type": m.topic.type_name,
            "message": schema.decode(&m.data)?.to_json(),
        });
        writeln!(out, "{line}").map_err(|e| super::BagError::io("stdout", e))?;
    }
    Ok(warnings)
}
