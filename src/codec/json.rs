//! JSON documents parsed with field paths in their errors, shared by both transports (REST
//! bodies, the gRPC motor document) so that one bad field reads the same on either.

use serde::de::DeserializeOwned;

/// Where a JSON document is wrong and why.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JsonError {
    /// The path of the bad value (`.` for the document itself, `cycles[3].speed`, …).
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

impl JsonError {
    fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Parses JSON; errors name the JSON path of the offending value.
///
/// # Errors
/// [`JsonError`] with `field` = the path (`.` for the document).
pub fn parse<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, JsonError> {
    // Fast path without path tracking; only a failed parse pays for a second, tracked one.
    if let Ok(v) = serde_json::from_slice(bytes) {
        return Ok(v);
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let result: Result<T, _> = serde_path_to_error::deserialize(de);
    let value = result.map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if inner.is_eof() || (inner.is_syntax() && path == ".") {
            return JsonError::new(".", format!("malformed JSON: {inner}"));
        }
        if inner.is_syntax() {
            // A lexical problem inside a value (a number out of f64 range, e.g. 1e999).
            return JsonError::new(
                path,
                format!(
                    "not a valid finite JSON value: {}",
                    strip_position(&inner.to_string())
                ),
            );
        }
        let msg = inner.to_string();
        // serde reports a missing field on its parent; name the field itself.
        if let Some(rest) = msg.strip_prefix("missing field `")
            && let Some(name) = rest.split('`').next()
        {
            let field = if path == "." {
                name.to_owned()
            } else {
                format!("{path}.{name}")
            };
            return JsonError::new(field, "missing field");
        }
        JsonError::new(path, strip_position(&msg))
    })?;
    Ok(value)
}

fn strip_position(msg: &str) -> String {
    match msg.find(" at line ") {
        Some(i) => msg[..i].to_owned(),
        None => msg.to_owned(),
    }
}
