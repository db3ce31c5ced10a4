//! API tokens and the server key (SQLite).

use super::SqliteStore;
use crate::store::{StoreError, TokenRow};

macro_rules! token_columns {
    () => {
        "token_id, tenant, role, hash, label, created_at, revoked_at"
    };
}

impl SqliteStore {
    pub(crate) async fn auth_key(&self, fresh: &[u8]) -> Result<Vec<u8>, StoreError> {
        sqlx::query("insert or ignore into auth_key (auth_key_id, key) values (1, ?1)")
            .bind(fresh)
            .execute(&mut *self.writer.conn().await?)
            .await?;
        Ok(
            sqlx::query_scalar("select key from auth_key where auth_key_id = 1")
                .fetch_one(&mut *self.writer.conn().await?)
                .await?,
        )
    }

    pub(crate) async fn insert_token(
        &self,
        tenant: &str,
        role: &str,
        hash: &[u8],
        label: Option<&str>,
    ) -> Result<TokenRow, StoreError> {
        Ok(sqlx::query_as(concat!(
            "insert into token (tenant, role, hash, label) values (?1, ?2, ?3, ?4) returning ",
            token_columns!()
        ))
        .bind(tenant)
        .bind(role)
        .bind(hash)
        .bind(label)
        .fetch_one(&mut *self.writer.conn().await?)
        .await?)
    }

    pub(crate) async fn get_token(&self, token_id: i64) -> Result<Option<TokenRow>, StoreError> {
        Ok(sqlx::query_as(concat!(
            "select ",
            token_columns!(),
            " from token where token_id = ?1"
        ))
        .bind(token_id)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub(crate) async fn list_tokens(&self) -> Result<Vec<TokenRow>, StoreError> {
        Ok(sqlx::query_as(concat!(
            "select ",
            token_columns!(),
            " from token order by token_id"
        ))
        .fetch_all(&self.pool)
        .await?)
    }

    pub(crate) async fn revoke_token(&self, token_id: i64) -> Result<bool, StoreError> {
        let r = sqlx::query(concat!(
            "update token set revoked_at = ",
            now!(),
            " where token_id = ?1 and revoked_at is null"
        ))
        .bind(token_id)
        .execute(&mut *self.writer.conn().await?)
        .await?;
        Ok(r.rows_affected() == 1)
    }

    pub(crate) async fn count_tokens(&self) -> Result<i64, StoreError> {
        Ok(sqlx::query_scalar("select count(*) from token")
            .fetch_one(&mut *self.writer.conn().await?)
            .await?)
    }
}
