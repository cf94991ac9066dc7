//! Field (de)serializers that keep the printed summaries as the hand-written ones were, and
//! readable whatever the numbers.

use std::path::PathBuf;

use serde::{Deserialize, Deserializer, Serializer};

/// Reads `null` as NaN. serde_json writes a non-finite float as `null`; a diverged learner's
/// summary must still read (with NaN where it had NaN or ±∞) rather than fail like a summary
/// with a field missing. A missing key still fails: `deserialize_with` gives no default.
pub(crate) fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Writes `v` rounded to tenths, the digits `{:.1}` printed: the loop's lateness is read by
/// people, and below 0.1 µs it is the clock's noise.
pub(crate) fn tenths<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_f64(format!("{v:.1}").parse().unwrap_or(*v))
}

/// Writes a path as text, lossily: serde's own `Path` impl fails on a path that is not UTF-8,
/// and a summary must always print (the hand-written one used `Path::display` too).
pub(crate) fn lossy_path<S: Serializer>(p: &Option<PathBuf>, s: S) -> Result<S::Ok, S::Error> {
    match p {
        Some(p) => s.serialize_some(&p.to_string_lossy()),
        None => s.serialize_none(),
    }
}
