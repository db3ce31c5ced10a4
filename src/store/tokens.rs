//! API tokens and the key their hashes are made with (schema: `migrations/0070_tokens.sql`,
//! `migrations/postgres/0001_initial.sql`). The store keeps rows only; generating, hashing and
//! checking tokens is `app::auth`'s.

/// A token row (never the plaintext: only its keyed hash).
#[derive(Clone, Debug, PartialEq, Eq, sqlx::FromRow)]
pub struct TokenRow {
    /// Id (the `<id>` part of the token).
    pub token_id: i64,
    /// Tenant the token acts for.
    pub tenant: String,
    /// Role name (`ingest`, `read`, `plan`, `admin`).
    pub role: String,
    /// HMAC-SHA256 of the secret under the server key.
    pub hash: Vec<u8>,
    /// Free-text label given at creation.
    pub label: Option<String>,
    /// Creation time (RFC 3339, UTC).
    pub created_at: String,
    /// Revocation time, if revoked.
    pub revoked_at: Option<String>,
}
