//! API tokens and the key their hashes are made with (schema: `migrations/0070_tokens.sql`).
//! The store keeps rows only; generating, hashing and checking tokens is `app::auth`'s.

use super::{Store, StoreError};
use sqlx::Row;
use sqlx::sqlite::SqliteRow;

/// A token row (never the plaintext: only its keyed hash).
#[derive(Clone, Debug, PartialEq, Eq)]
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

fn token_from_row(r: &SqliteRow) -> Result<TokenRow, StoreError> {
    Ok(TokenRow {
        token_id: r.try_get("token_id")?,
        tenant: r.try_get("tenant")?,
        role: r.try_get("role")?,
        hash: r.try_get("hash")?,
        label: r.try_get("label")?,
        created_at: r.try_get("created_at")?,
        revoked_at: r.try_get("revoked_at")?,
    })
}

impl Store {
    /// The server's HMAC key; `fresh` is stored first if there is none yet (so concurrent first
    /// starts agree on one key).
    ///
    /// # Errors
    /// Database errors.
    pub async fn auth_key(&self, fresh: &[u8]) -> Result<Vec<u8>, StoreError> {
        sqlx::query("insert or ignore into auth_key (auth_key_id, key) values (1, ?1)")
            .bind(fresh)
            .execute(&self.writer)
            .await?;
        let row = sqlx::query("select key from auth_key where auth_key_id = 1")
            .fetch_one(&self.writer)
            .await?;
        Ok(row.try_get("key")?)
    }

    /// Inserts a token row (its hash computed by the caller).
    ///
    /// # Errors
    /// Database errors.
    pub async fn insert_token(
        &self,
        tenant: &str,
        role: &str,
        hash: &[u8],
        label: Option<&str>,
    ) -> Result<TokenRow, StoreError> {
        let row = sqlx::query(
            "insert into token (tenant, role, hash, label) values (?1, ?2, ?3, ?4) \
             returning token_id, tenant, role, hash, label, created_at, revoked_at",
        )
        .bind(tenant)
        .bind(role)
        .bind(hash)
        .bind(label)
        .fetch_one(&self.writer)
        .await?;
        token_from_row(&row)
    }

    /// One token by id.
    ///
    /// # Errors
    /// Database errors.
    pub async fn get_token(&self, token_id: i64) -> Result<Option<TokenRow>, StoreError> {
        sqlx::query(
            "select token_id, tenant, role, hash, label, created_at, revoked_at \
             from token where token_id = ?1",
        )
        .bind(token_id)
        .fetch_optional(&self.pool)
        .await?
        .as_ref()
        .map(token_from_row)
        .transpose()
    }

    /// Every token, by id (revoked ones included).
    ///
    /// # Errors
    /// Database errors.
    pub async fn list_tokens(&self) -> Result<Vec<TokenRow>, StoreError> {
        sqlx::query(
            "select token_id, tenant, role, hash, label, created_at, revoked_at \
             from token order by token_id",
        )
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(token_from_row)
        .collect()
    }

    /// Marks a token revoked; false if it does not exist or was revoked already.
    ///
    /// # Errors
    /// Database errors.
    pub async fn revoke_token(&self, token_id: i64) -> Result<bool, StoreError> {
        let r = sqlx::query(
            "update token set revoked_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') where token_id = ?1 and revoked_at is null",
        )
        .bind(token_id)
        .execute(&self.writer)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    /// Number of tokens ever created (revoked included): zero means a first start.
    ///
    /// # Errors
    /// Database errors.
    pub async fn count_tokens(&self) -> Result<i64, StoreError> {
        let row = sqlx::query("select count(*) as n from token")
            .fetch_one(&self.writer)
            .await?;
        Ok(row.try_get("n")?)
    }
}
