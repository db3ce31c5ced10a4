//! Jobs (PostgreSQL): a queue shared by every replica.
//!
//! - A claim takes the oldest queued row with `FOR UPDATE SKIP LOCKED`: concurrent claims
//!   (other workers, other replicas) skip a row being claimed instead of waiting for it, and
//!   each job is handed to exactly one of them.
//! - A claim is a lease: `claimed_by` names the replica and `lease_expires_at` is renewed by
//!   its heartbeat ([`PgStore::renew_job_lease`]) while the fit runs. A job whose replica
//!   died stops being renewed; once the lease has expired, the next claim anywhere counts
//!   the interruption and re-queues it (or fails it after `--job-max-attempts`), and another
//!   replica runs it from the start (the seed is in its params).
//! - Every write of a running job is fenced on `claimed_by = this replica` (`succeed_job`
//!   also on the claim's `attempts`), so a replica that lost its lease (a long pause) cannot
//!   finish a job another replica now runs: a job finishes exactly once.

use super::PgStore;
use crate::store::rows::{JobCountRow, JobRow, convert, job_counts};
use crate::store::{Job, JobStatus, RulDoc, RulSource, StoreError, json_text, parse_json};
use serde_json::Value;
use std::sync::atomic::Ordering;

/// The advisory lock that serialises job creation across replicas (the queue capacity check).
const QUEUE_LOCK: i64 = 0x006d_7068_6d6a_6f62; // "mphmjob"

impl PgStore {
    pub(crate) async fn create_job(
        &self,
        motor_id: i64,
        params: &Value,
        capacity: u32,
    ) -> Result<Job, StoreError> {
        // Under READ COMMITTED two replicas could both count `capacity - 1` queued jobs and
        // both insert; the transaction-scoped advisory lock makes count-and-insert atomic.
        let mut tx = self.pool.begin().await?;
        sqlx::query("select pg_advisory_xact_lock($1)")
            .bind(QUEUE_LOCK)
            .execute(&mut *tx)
            .await?;
        let row: Option<JobRow> = sqlx::query_as(concat!(
            "insert into job (motor_id, kind, params) select $1, 'prognosis', $2 \
             where (select count(*) from job where status = 'queued') < $3 returning ",
            job_columns!()
        ))
        .bind(motor_id)
        .bind(json_text(params))
        .bind(i64::from(capacity))
        .fetch_optional(&mut *tx)
        .await?;
        let job = row.ok_or(StoreError::QueueFull { capacity })?.try_into()?;
        tx.commit().await?;
        Ok(job)
    }

    pub(crate) async fn get_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let row: Option<JobRow> = sqlx::query_as(concat!(
            "select ",
            job_columns!(),
            " from job where job_id = $1"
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
            " from job where motor_id = $1 order by job_id desc limit $2"
        ))
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn claim_next_job(&self) -> Result<Option<Job>, StoreError> {
        self.recover_where(None).await?;
        let row: Option<JobRow> = sqlx::query_as(concat!("update job set status = 'running', attempts = attempts + 1, progress = 0, started_at = ", now!(), ", \
             claimed_by = $1, lease_expires_at = clock_timestamp() + $2 * interval '1 millisecond' \
             where job_id = (select job_id from job where status = 'queued' order by job_id limit 1 for update skip locked) \
             returning ", job_columns!()))
        .bind(self.replica_id())
        .bind(self.lease_millis())
        .fetch_optional(&self.pool)
        .await?;
        row.map(Job::try_from).transpose()
    }

    pub(crate) async fn renew_job_lease(&self, job_id: i64) -> Result<Option<bool>, StoreError> {
        Ok(sqlx::query_scalar(
            "update job set lease_expires_at = clock_timestamp() + $3 * interval '1 millisecond' \
             where job_id = $1 and status = 'running' and claimed_by = $2 returning cancel_requested",
        )
        .bind(job_id)
        .bind(self.replica_id())
        .bind(self.lease_millis())
        .fetch_optional(&self.pool)
        .await?)
    }

    pub(crate) async fn set_job_progress(
        &self,
        job_id: i64,
        progress: f64,
    ) -> Result<(), StoreError> {
        sqlx::query(
            "update job set progress = $2 where job_id = $1 and status = 'running' and claimed_by = $3",
        )
        .bind(job_id)
        .bind(progress.clamp(0.0, 1.0))
        .bind(self.replica_id())
        .execute(&self.pool)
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
        let mut tx = self.pool.begin().await?;
        // The row lock this update takes orders it against a concurrent cancel: whichever
        // commits first wins, and the other's `where` sees the winner's row.
        let r = sqlx::query(concat!("update job set status = 'succeeded', progress = 1, result = $2, error = null, finished_at = ", now!(), ", \
             lease_expires_at = null \
             where job_id = $1 and status = 'running' and not cancel_requested and claimed_by = $3 and attempts = $4"))
        .bind(job.job_id)
        .bind(json_text(result))
        .bind(self.replica_id())
        .bind(job.attempts)
        .execute(&mut *tx)
        .await?;
        if r.rows_affected() != 1 {
            return Ok(false);
        }
        sqlx::query("insert into posterior (job_id, posterior) values ($1, $2) on conflict (job_id) do update set posterior = excluded.posterior")
            .bind(job.job_id)
            .bind(json_text(posterior))
            .execute(&mut *tx)
            .await?;
        super::rul::upsert_rul(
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
             status = case when $2::text = 'failed' and cancel_requested then 'cancelled' else $2::text end, \
             error = case when $2::text = 'failed' and cancel_requested then 'cancelled by request' else $3::text end, \
             finished_at = ", now!(), ", lease_expires_at = null \
             where job_id = $1 and (status = 'queued' or (status = 'running' and claimed_by = $4))"))
        .bind(job_id)
        .bind(status.as_str())
        .bind(error)
        .bind(self.replica_id())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub(crate) async fn requeue_job(&self, job_id: i64) -> Result<(), StoreError> {
        sqlx::query(
            "update job set status = 'queued', progress = 0, claimed_by = null, lease_expires_at = null \
             where job_id = $1 and status = 'running' and claimed_by = $2",
        )
        .bind(job_id)
        .bind(self.replica_id())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub(crate) async fn recover_jobs(&self, max_attempts: u32) -> Result<u64, StoreError> {
        self.max_attempts
            .store(max_attempts.max(1), Ordering::Relaxed);
        // This replica's own claims (a restart under the same --replica-id) are interrupted
        // now; other replicas' only once their lease expired.
        self.recover_where(Some(self.replica_id())).await
    }

    /// Recovers the running jobs whose lease expired, and those claimed by `own` (this
    /// replica, at startup): cancel-requested ones end `cancelled`, the others count an
    /// interruption and go back to the queue, or fail once they reach the attempt limit.
    /// Each row is updated by one statement, so replicas recovering at once count it once.
    async fn recover_where(&self, own: Option<&str>) -> Result<u64, StoreError> {
        sqlx::query(concat!(
            "update job set status = 'cancelled', error = 'cancelled by request', finished_at = ",
            now!(),
            ", \
             lease_expires_at = null where status = 'running' and cancel_requested \
             and (claimed_by = $1 or coalesce(lease_expires_at, '-infinity') < clock_timestamp())"
        ))
        .bind(own)
        .execute(&self.pool)
        .await?;
        let statuses: Vec<String> = sqlx::query_scalar(concat!("update job set interruptions = interruptions + 1, \
             status = case when interruptions + 1 >= $1 then 'failed' else 'queued' end, \
             progress = case when interruptions + 1 >= $1 then progress else 0 end, \
             error = case when interruptions + 1 >= $1 then \
                 'the worker process stopped ' || (interruptions + 1) || ' times while running this job \
                 (crash or kill); not retried after ' || $1::bigint || ' attempts (serve --job-max-attempts)' \
                 else error end, \
             finished_at = case when interruptions + 1 >= $1 then ", now!(), " else finished_at end, \
             claimed_by = null, lease_expires_at = null \
             where status = 'running' and (claimed_by = $2 or coalesce(lease_expires_at, '-infinity') < clock_timestamp()) \
             returning status"))
        .bind(self.max_attempts())
        .bind(own)
        .fetch_all(&self.pool)
        .await?;
        let failed = statuses.iter().filter(|s| *s == "failed").count();
        let queued = statuses.len() - failed;
        if failed > 0 {
            tracing::warn!(
                jobs = failed,
                max_attempts = self.max_attempts(),
                "jobs failed after repeatedly stopping their worker process"
            );
        }
        if queued > 0 {
            tracing::info!(jobs = queued, "interrupted jobs re-queued");
        }
        Ok(queued as u64)
    }

    pub(crate) async fn cancel_job(&self, job_id: i64) -> Result<Option<Job>, StoreError> {
        let mut tx = self.pool.begin().await?;
        sqlx::query(concat!(
            "update job set status = 'cancelled', error = 'cancelled by request', finished_at = ",
            now!(),
            " \
             where job_id = $1 and status = 'queued'"
        ))
        .bind(job_id)
        .execute(&mut *tx)
        .await?;
        sqlx::query(
            "update job set cancel_requested = true where job_id = $1 and status = 'running'",
        )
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
            " from job where motor_id = $1 and status = 'succeeded' \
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
            " from job where motor_id = $1 and status = 'succeeded' order by job_id limit $2"
        ))
        .bind(motor_id)
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }

    pub(crate) async fn get_posterior(&self, job_id: i64) -> Result<Option<Value>, StoreError> {
        let text: Option<String> =
            sqlx::query_scalar("select posterior from posterior where job_id = $1")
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
             where $1::text is null or m.tenant = $1 group by j.status",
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
            " from job where status in ('queued', 'running') order by job_id limit $1"
        ))
        .bind(i64::from(limit))
        .fetch_all(&self.pool)
        .await?;
        convert(rows)
    }
}
