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
    // serde's derived structs also take a JSON array (their fields in order), so `[]` would
    // pass for a struct whose fields all have defaults: a struct body must be an object.
    if let Some(&first) = bytes.iter().find(|b| !b.is_ascii_whitespace())
        && first != b'{'
        && expects_object::<T>()
    {
        return Err(JsonError::new(".", "expected a JSON object"));
    }
    // Fast path without path tracking; only a failed parse pays for a second, tracked one.
    if let Ok(v) = serde_json::from_slice(bytes) {
        return Ok(v);
    }
    // JSON has one number type: `2.0` is the integer 2 (JSON Schema says so too, and clients
    // that write every number as a double send it). serde takes it for an `f64` only, so a
    // failed parse is retried with whole numbers spelled as integers; only if that fails too is
    // the error reported, from the document as sent.
    if let Ok(mut doc) = serde_json::from_slice::<serde_json::Value>(bytes)
        && whole_numbers_as_integers(&mut doc)
        && let Ok(v) = serde_json::from_value(doc)
    {
        return Ok(v);
    }
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let result: Result<T, _> = serde_path_to_error::deserialize(de);
    let value = result.map_err(|e| {
        let path = crate::core::spec::field_path(e.path());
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

/// Rewrites every float with no fractional part (within ±2⁵³, where a double spells each
/// integer exactly) as an integer; true if it changed anything.
fn whole_numbers_as_integers(v: &mut serde_json::Value) -> bool {
    use serde_json::Value;
    const EXACT: f64 = 9_007_199_254_740_992.0; // 2^53
    match v {
        Value::Number(n) if n.is_f64() => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x.is_finite() && x.fract() == 0.0 && x.abs() <= EXACT {
                // In range and whole, so the casts are exact.
                *v = if x < 0.0 {
                    Value::from(x as i64)
                } else {
                    Value::from(x as u64)
                };
                true
            } else {
                false
            }
        }
        Value::Array(a) => a
            .iter_mut()
            .fold(false, |changed, x| whole_numbers_as_integers(x) | changed),
        Value::Object(o) => o
            .values_mut()
            .fold(false, |changed, x| whole_numbers_as_integers(x) | changed),
        _ => false,
    }
}

fn strip_position(msg: &str) -> String {
    match msg.find(" at line ") {
        Some(i) => msg[..i].to_owned(),
        None => msg.to_owned(),
    }
}

/// What `T`'s `Deserialize` asks of a deserializer: a struct (with its field names) or a map
/// (`object`), read by handing it a probe that records the request and then fails.
struct Shape {
    object: bool,
    fields: &'static [&'static str],
}

fn shape<T: DeserializeOwned>() -> Shape {
    use serde::de::{self, Visitor};

    struct Probe<'a>(&'a mut Shape);

    impl<'de> de::Deserializer<'de> for Probe<'_> {
        type Error = de::value::Error;

        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            Err(de::Error::custom("probe"))
        }

        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _name: &'static str,
            fields: &'static [&'static str],
            _visitor: V,
        ) -> Result<V::Value, Self::Error> {
            *self.0 = Shape {
                object: true,
                fields,
            };
            Err(de::Error::custom("probe"))
        }

        fn deserialize_map<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Self::Error> {
            self.0.object = true;
            Err(de::Error::custom("probe"))
        }

        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes
            byte_buf option unit unit_struct newtype_struct seq tuple tuple_struct enum
            identifier ignored_any
        }
    }

    let mut shape = Shape {
        object: false,
        fields: &[],
    };
    let _ = T::deserialize(Probe(&mut shape));
    shape
}

/// True if `T` deserializes from a map or a struct, so that its JSON must be an object.
fn expects_object<T: DeserializeOwned>() -> bool {
    shape::<T>().object
}

/// The field names a struct's derived `Deserialize` accepts, read from the derive itself
/// (serde hands them to `Deserializer::deserialize_struct`), so that an error can list them
/// without a hand-kept copy. Empty for a type that is not a plain struct (a `flatten`ed
/// struct deserializes as a map and names no fields).
pub fn struct_fields<T: DeserializeOwned>() -> &'static [&'static str] {
    shape::<T>().fields
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_key_is_named_as_json_spells_it() {
        let e = parse::<T>(br#"{"n": 1, "": 0}"#).unwrap_err();
        assert_eq!(e.field, "\"\"", "{e:?}");
        assert!(e.reason.contains("unknown field"), "{e:?}");
        let e = parse::<Vec<T>>(br#"[{"n": 1, "": 0}]"#).unwrap_err();
        assert!(!e.field.is_empty() && e.field.ends_with("\"\""), "{e:?}");
    }

    #[derive(serde::Deserialize, Debug, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct T {
        n: u32,
        ids: Vec<i64>,
        x: f64,
    }

    #[derive(serde::Deserialize, Debug, PartialEq, Default)]
    #[serde(default, deny_unknown_fields)]
    struct Options {
        labels: std::collections::BTreeMap<String, String>,
    }

    #[test]
    fn a_struct_body_must_be_an_object() {
        assert_eq!(parse::<Options>(b" {}").unwrap(), Options::default());
        for body in [&b"[]"[..], b" [ ]", b"\"x\"", b"1", b"null"] {
            let e = parse::<Options>(body).unwrap_err();
            assert_eq!(
                (e.field.as_str(), e.reason.as_str()),
                (".", "expected a JSON object")
            );
        }
        // Arrays and values stay what they are.
        assert_eq!(parse::<Vec<u32>>(b"[1]").unwrap(), vec![1]);
        assert_eq!(
            parse::<serde_json::Value>(b"[]").unwrap(),
            serde_json::json!([])
        );
    }

    #[test]
    fn whole_floats_are_integers_and_fractions_are_not() {
        let t: T = parse(br#"{"n": 3.0, "ids": [-2.0, 5], "x": 2.0}"#).unwrap();
        assert_eq!(
            t,
            T {
                n: 3,
                ids: vec![-2, 5],
                x: 2.0
            }
        );
        let e = parse::<T>(br#"{"n": 3.5, "ids": [], "x": 1}"#).unwrap_err();
        assert_eq!(e.field, "n");
        let e = parse::<T>(br#"{"n": 1, "ids": [1e300], "x": 1}"#).unwrap_err();
        assert_eq!(e.field, "ids[0]");
        let e = parse::<T>(br#"{"n": -1.0, "ids": [], "x": 1}"#).unwrap_err();
        assert_eq!(e.field, "n");
    }
}
