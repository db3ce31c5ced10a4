//! Jobs (SQLite): the durable queue. SQLite serialises every write on the one writer
//! connection, so a claim is one `UPDATE … RETURNING` and needs no lease: a job left
//! `running` can only belong to a process that stopped, and [`SqliteStore::recover_jobs`]
//! handles it at the next start.

use super::{SqliteStore, rul::upsert_rul};
use crate::store::rows::{JobCountRow, JobRow, convert, job_counts};
use crate::store::{Job, JobStatus, RulDoc, RulSource, StoreError, json_text, parse_json};
use serde_json::Value;
use sqlx::Connection as _;

impl SqliteStore {
    pub(crate) async fn create_job(
        &self,
        motor_id: i64,
        params: &Value,
        capacity: u32,
    ) -> Result<Job, StoreError> {
        // The count and the insert are one statement on the single writer, so the capacity
        // holds under concurrency.
        let row: Option<JobRow> = sqlx::query_as(concat!(
            "insert into job (motor_id, kind, params) select ?1, 'prognosis', ?2 \
             where (select count(*) from job where status = 'queued') < ?3 returning ",
            job_columns!()
        ))
        .bind(motor_id)
        .bind(json_text(params))
        .bind(i64::from(capacity))
        .fetch_optional(&mut *self.writer.conn().await?)
        .await?;
        row.ok_or(StoreError::QueueFull { capacity })?.try_into()
    }

    pub(crate) async fn get_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let row: Option<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where job_id = ?1"
        ))
        .bind(job_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(Job::try_from).transpose()
    }

    pub(crate) async fn list_jobs(
        &self,
        motor_id: i64,
        limit: u32,
    ) -> Result<Vec<Job>, StoreError> {
        let rows: Vec<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where motor_id = ?1 order by job_id desc limit ?2"
        ))
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn claim_next_job(&self) -> Result<Option<Job>, StoreError> {
        let row: Option<JobRow> = sqlx::query_as(concat!("update job set status = 'running', attempts = attempts + 1, progress = 0, started_at = ", now!(), " \
             where job_id = (select job_id from job where status = 'queued' order by job_id limit 1) and status = 'queued' \
             returning ", job_columns!()))
        .fetch_optional(&mut *self.writer.conn().await?)
        .await?;
        row.map(Job::try_from).transpose()
    }

    pub(crate) async fn renew_job_lease(&self, job_id: i64) -> Result<Option<bool>, StoreError> {
        let v: Option<bool> = sqlx::query_scalar(
            "select cancel_requested from job where job_id = ?1 and status = 'running'",
        )
        .bind(job_id)
        .fetch_optional(&self.pool)
        .await?;
        Ok(v)
    }

    pub(crate) async fn set_job_progress(
        &self,
        job_id: i64,
        progress: f64,
    ) -> Result<(), StoreError> {
        sqlx::query("update job set progress = ?2 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .bind(progress.clamp(0.0, 1.0))
            .execute(&mut *self.writer.conn().await?)
            .await?;
        Ok(())
    }

    pub(crate) async fn succeed_job(
        &self,
        job: &Job,
        posterior: &Value,
        current_cycle: u32,
        rul: RulDoc<'_>,
    ) -> Result<bool, StoreError> {
        let result = rul.result;
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        let r = sqlx::query(concat!("update job set status = 'succeeded', progress = 1, result = ?2, error = null, finished_at = ", now!(), " \
             where job_id = ?1 and status = 'running' and cancel_requested = 0"))
        .bind(job.job_id)
        .bind(json_text(result))
        .execute(&mut *tx)
        .await?;
        if r.rows_affected() != 1 {
            return Ok(false);
        }
        sqlx::query("insert into posterior (job_id, posterior) values (?1, ?2) on conflict (job_id) do update set posterior = excluded.posterior")
            .bind(job.job_id)
            .bind(json_text(posterior))
            .execute(&mut *tx)
            .await?;
        upsert_rul(
            &mut tx,
            job.motor_id,
            RulSource::Job,
            Some(job.job_id),
            current_cycle,
            rul,
        )
        .await?;
        tx.commit().await?;
        Ok(true)
    }

    pub(crate) async fn finish_job(
        &self,
        job_id: i64,
        status: JobStatus,
        error: Option<&str>,
    ) -> Result<(), StoreError> {
        // A failure after an accepted cancel ends `cancelled` too (the cancel was answered 200).
        sqlx::query(concat!("update job set \
             status = case when ?2 = 'failed' and cancel_requested = 1 then 'cancelled' else ?2 end, \
             error = case when ?2 = 'failed' and cancel_requested = 1 then 'cancelled by request' else ?3 end, \
             finished_at = ", now!(), " where job_id = ?1 and status in ('running', 'queued')"))
        .bind(job_id)
        .bind(status.as_str())
        .bind(error)
        .execute(&mut *self.writer.conn().await?)
        .await?;
        Ok(())
    }

    pub(crate) async fn requeue_job(&self, job_id: i64) -> Result<(), StoreError> {
        sqlx::query("update job set status = 'queued', progress = 0 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .execute(&mut *self.writer.conn().await?)
            .await?;
        Ok(())
    }

    pub(crate) async fn recover_jobs(&self, max_attempts: u32) -> Result<u64, StoreError> {
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        sqlx::query(concat!(
            "update job set status = 'cancelled', error = 'cancelled by request', finished_at = ",
            now!(),
            " \
             where status = 'running' and cancel_requested = 1"
        ))
        .execute(&mut *tx)
        .await?;
        sqlx::query("update job set interruptions = interruptions + 1 where status = 'running'")
            .execute(&mut *tx)
            .await?;
        let failed = sqlx::query(concat!("update job set status = 'failed', \
             error = 'the worker process stopped ' || interruptions || ' times while running this job \
             (crash or kill); not retried after ' || ?1 || ' attempts (serve --job-max-attempts)', \
             finished_at = ", now!(), " where status = 'running' and interruptions >= ?1"))
        .bind(i64::from(max_attempts.max(1)))
        .execute(&mut *tx)
        .await?;
        if failed.rows_affected() > 0 {
            tracing::warn!(
                jobs = failed.rows_affected(),
                max_attempts,
                "jobs failed after repeatedly stopping the worker process"
            );
        }
        let r =
            sqlx::query("update job set status = 'queued', progress = 0 where status = 'running'")
                .execute(&mut *tx)
                .await?;
        tx.commit().await?;
        Ok(r.rows_affected())
    }

    pub(crate) async fn cancel_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let mut w = self.writer.conn().await?;
        let mut tx = w.begin().await?;
        sqlx::query(concat!(
            "update job set status = 'cancelled', error = 'cancelled by request', finished_at = ",
            now!(),
            " \
             where job_id = ?1 and status = 'queued'"
        ))
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        sqlx::query("update job set cancel_requested = 1 where job_id = ?1 and status = 'running'")
            .bind(job_id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        self.get_job(job_id).await
    }

    pub(crate) async fn latest_succeeded_job(
        &self,
        motor_id: i64,
    ) -> Result<Option<Job>, StoreError> {
        let row: Option<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where motor_id = ?1 and status = 'succeeded' \
             order by job_id desc limit 1"
        ))
        .bind(motor_id)
        .fetch_optional(&self.pool)
        .await?;
        row.map(Job::try_from).transpose()
    }

    pub(crate) async fn succeeded_jobs(
        &self,
        motor_id: i64,
        limit: u32,
    ) -> Result<Vec<Job>, StoreError> {
        let rows: Vec<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where motor_id = ?1 and status = 'succeeded' order by job_id limit ?2"
        ))
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn get_posterior(&self, job_id: i64) -> Result<Option<Value>, StoreError> {
        let text: Option<String> =
            sqlx::query_scalar("select posterior from posterior where job_id = ?1")
                .bind(job_id)
                .fetch_optional(&self.pool)
                .await?;
        text.map(|t| parse_json("posterior.posterior", &t))
            .transpose()
    }

    pub(crate) async fn job_counts(
        &self,
        tenant: Option<&str>,
    ) -> Result<Vec<(JobStatus, i64)>, StoreError> {
        let rows: Vec<JobCountRow> = sqlx::query_as(
            "select j.status, count(*) as n from job j join motor m on m.motor_id = j.motor_id \
             where ?1 is null or m.tenant = ?1 group by j.status",
        )
        .bind(tenant)
        .fetch_all(&self.pool)
        .await?;
        Ok(job_counts(rows))
    }

    pub(crate) async fn active_jobs(&self, limit: u32) -> Result<Vec<Job>, StoreError> {
        let rows: Vec<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where status in ('queued', 'running') order by job_id limit ?1"
        ))
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }
}
