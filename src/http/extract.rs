//! Request parsing that reports failures in the service's error format: malformed JSON,
//! wrong types, missing fields and oversized bodies all become an [`AppError`] naming the
//! field, never axum's plain-text rejections.

use super::error::HttpError;
use crate::app::AppError;
use axum::body::Bytes;
use axum::extract::{FromRequest, Request};
use axum::http::{StatusCode, header};
use serde::de::DeserializeOwned;

/// A JSON body parsed with field paths in its errors.
#[derive(Debug)]
pub struct JsonBody<T>(pub T);

impl<S, T> FromRequest<S> for JsonBody<T>
where
    S: Send + Sync,
    T: DeserializeOwned,
{
    type Rejection = HttpError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if let Some(ct) = req.headers().get(header::CONTENT_TYPE)
            && !is_json(ct.to_str().unwrap_or(""))
        {
            return Err(AppError::invalid("content-type", "expected application/json").into());
        }
        let bytes = read_body(req, state).await?;
        Ok(Self(parse_json(&bytes)?))
    }
}

/// True for `application/json` and `application/*+json`.
pub fn is_json(content_type: &str) -> bool {
    let mime = content_type
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    mime == "application/json" || (mime.starts_with("application/") && mime.ends_with("+json"))
}

/// Reads the whole body, mapping the body-limit rejection to 413.
///
/// # Errors
/// [`AppError::TooLarge`] over the limit, [`AppError::InvalidInput`] for an unreadable body.
pub async fn read_body<S: Send + Sync>(req: Request, state: &S) -> Result<Bytes, HttpError> {
    Bytes::from_request(req, state).await.map_err(|rejection| {
        if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::TooLarge {
                what: "the request body".into(),
                limit: "the configured body limit".into(),
            }
            .into()
        } else if is_body_timeout(&rejection) {
            AppError::Timeout {
                what: "the request body".into(),
            }
            .into()
        } else {
            AppError::invalid("body", "the request body could not be read").into()
        }
    })
}

/// True when the body failed because the body-read deadline passed.
fn is_body_timeout(rejection: &axum::extract::rejection::BytesRejection) -> bool {
    let mut e: Option<&(dyn std::error::Error + 'static)> = Some(rejection);
    while let Some(err) = e {
        if err.is::<tower_http::timeout::TimeoutError>() {
            return true;
        }
        e = err.source();
    }
    false
}

/// Parses a JSON body with [`crate::codec::json::parse`]; its error becomes
/// [`AppError::InvalidInput`] naming the field (`.` for the document).
///
/// # Errors
/// [`AppError::InvalidInput`] with `field` = the path.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, AppError> {
    crate::codec::json::parse(bytes).map_err(|e| AppError::invalid(e.field, e.reason))
}

/// Parses a path segment as an id.
///
/// # Errors
/// [`AppError::InvalidInput`] on `field`.
pub fn parse_id(field: &str, s: &str) -> Result<i64, AppError> {
    s.parse::<i64>()
        .ok()
        .filter(|v| *v > 0)
        .ok_or_else(|| AppError::invalid(field, format!("{s:?} is not a positive integer id")))
}

/// Query-string pairs, percent-decoded, in order (repeated keys kept).
pub fn query_pairs(raw: Option<&str>) -> Vec<(String, String)> {
    raw.unwrap_or("")
        .split('&')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (k, v) = p.split_once('=').unwrap_or((p, ""));
            (percent_decode(k), percent_decode(v))
        })
        .collect()
}

fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'+' => out.push(b' '),
            b'%' if i + 2 < bytes.len() => {
                let hex = std::str::from_utf8(&bytes[i + 1..i + 3])
                    .ok()
                    .and_then(|h| u8::from_str_radix(h, 16).ok());
                match hex {
                    Some(b) => {
                        out.push(b);
                        i += 2;
                    }
                    None => out.push(b'%'),
                }
            }
            b => out.push(b),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Typed access to query parameters.
pub struct Query(pub Vec<(String, String)>);

impl Query {
    /// From the raw query string.
    pub fn new(raw: Option<&str>) -> Self {
        Self(query_pairs(raw))
    }

    /// Rejects parameters not in `known`.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the parameter.
    pub fn only(&self, known: &[&str]) -> Result<(), AppError> {
        match self.0.iter().find(|(k, _)| !known.contains(&k.as_str())) {
            Some((k, _)) => Err(AppError::invalid(
                k.clone(),
                format!(
                    "unknown query parameter; expected one of {}",
                    known.join(", ")
                ),
            )),
            None => Ok(()),
        }
    }

    /// The last value of `key`.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.0
            .iter()
            .rev()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }

    /// All values of `key`.
    pub fn all(&self, key: &str) -> Vec<String> {
        self.0
            .iter()
            .filter(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
            .collect()
    }

    /// `key` parsed, or `default`.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the parameter.
    pub fn parse<T: std::str::FromStr>(&self, key: &str, default: T) -> Result<T, AppError> {
        match self.get(key) {
            None => Ok(default),
            Some(v) => v
                .parse()
                .map_err(|_| AppError::invalid(key, format!("{v:?} is not valid here"))),
        }
    }

    /// `key` parsed if present.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the parameter.
    pub fn parse_opt<T: std::str::FromStr>(&self, key: &str) -> Result<Option<T>, AppError> {
        self.get(key)
            .map(|v| {
                v.parse()
                    .map_err(|_| AppError::invalid(key, format!("{v:?} is not valid here")))
            })
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn query_decoding() {
        let q = Query::new(Some("label=site%3Dlab&label=role=wheel&limit=5&x+y=a+b"));
        assert_eq!(
            q.all("label"),
            vec!["site=lab".to_owned(), "role=wheel".to_owned()]
        );
        assert_eq!(q.parse("limit", 10u32).unwrap(), 5);
        assert_eq!(q.get("x y"), Some("a b"));
        assert_eq!(percent_decode("100%"), "100%");
        assert_eq!(percent_decode("%4"), "%4");
    }

    #[test]
    fn json_errors_name_the_field() {
        #[derive(serde::Deserialize, Debug)]
        #[allow(dead_code)]
        struct T {
            a: Vec<f64>,
            b: u32,
        }
        let e = parse_json::<T>(br#"{"a": [1, null], "b": 1}"#).unwrap_err();
        assert_eq!(e.field(), Some("a[1]"));
        let e = parse_json::<T>(br#"{"a": [1]}"#).unwrap_err();
        assert_eq!(e.field(), Some("b"));
        let e = parse_json::<T>(br#"{"a": [1"#).unwrap_err();
        assert_eq!(e.field(), Some("."));
    }
}

/// The `POST /v1/motors` body: the MOTOR.json document with the optional service fields,
/// parsed by the app ([`crate::app::motors::NewMotorInput::from_document`]).
#[derive(Debug)]
pub struct MotorDocument(pub crate::app::motors::NewMotorInput);

impl<S: Send + Sync> FromRequest<S> for MotorDocument {
    type Rejection = HttpError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if let Some(ct) = req.headers().get(header::CONTENT_TYPE)
            && !is_json(ct.to_str().unwrap_or(""))
        {
            return Err(AppError::invalid("content-type", "expected application/json").into());
        }
        let bytes = read_body(req, state).await?;
        Ok(Self(crate::app::motors::NewMotorInput::from_document(
            &bytes,
        )?))
    }
}
