//! The durable job queue: claim with a lease, heartbeat, fenced progress and completion, retries,
//! cancellation and release.
//!
//! Our own small module rather than a library: riverqueue, the candidate named in the design, is a
//! Go library (with Go and Python clients) and has no Rust implementation, and no Rust crate we
//! found offers leases, attempt fencing and SKIP LOCKED claims on both SQLite and PostgreSQL.
//!
//! Fencing: a claim increments `attempt`; every write a worker makes afterwards names the attempt
//! it holds and only touches the row while `status = 'running' AND attempt = $n`. Once the lease
//! expired and another worker claimed the job, the attempt number moved on and the stale worker's
//! writes (progress, completion, artifact rows) change nothing.

use sqlx::{Any, Row, Transaction};

use crate::db::{Backend, Db, now_ms};
use crate::store::{
    self, ArtifactRow, JOB_COLUMNS, JobRow, StoreError, append_event_in, append_status_event_in,
    begin_write,
};

/// The right to work on one attempt of one job until `expires_at`.
#[derive(Clone, Debug, PartialEq)]
pub struct Lease {
    pub job_id: String,
    pub tenant_id: String,
    pub attempt: i64,
    pub worker_id: String,
}

/// A claimed job and the lease that fences its writes.
#[derive(Clone, Debug)]
pub struct Claim {
    pub job: JobRow,
    pub lease: Lease,
}

/// What a heartbeat learned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Heartbeat {
    /// The lease is renewed; `cancel_requested` tells the worker to stop the solver.
    Held { cancel_requested: bool },
    /// The attempt no longer holds the job: stop and write nothing.
    Lost,
}

/// How an attempt ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Publish these artifact rows (already uploaded under the attempt's keys) and the
    /// design's verification (`api::Verification` as JSON).
    Succeeded {
        artifacts: Vec<ArtifactRow>,
        verification: Option<String>,
    },
    /// A terminal failure (bad input, infeasible surface): never retried.
    Failed {
        code: String,
        message: String,
        report: Option<String>,
    },
    /// The run stopped because cancellation was requested.
    Cancelled,
    /// A transient failure: queued again after `delay_ms` unless the attempts are used up.
    Retry {
        code: String,
        message: String,
        delay_ms: i64,
    },
    /// The worker is shutting down: hand the job back without counting the attempt.
    Release,
}

/// Claims the next runnable job (queued and due, or running with an expired lease and attempts
/// left) for `worker_id`, starting a new attempt with a lease of `lease_ms`.
pub async fn claim_next_job(
    db: &Db,
    worker_id: &str,
    lease_ms: i64,
) -> Result<Option<Claim>, StoreError> {
    let now = now_ms();
    let pick = "SELECT id FROM jobs WHERE (status = 'queued' AND run_after <= $3) \
                OR (status = 'running' AND lease_expires_at < $3 AND attempt < attempts_max AND cancel_requested = 0) \
                ORDER BY run_after, id LIMIT 1";
    let lock = match db.backend {
        Backend::Postgres => " FOR UPDATE SKIP LOCKED",
        Backend::Sqlite => "",
    };
    let sql = format!(
        "UPDATE jobs SET status = 'running', attempt = attempt + 1, lease_owner = $1, lease_expires_at = $2, \
         progress = NULL, started_at = COALESCE(started_at, $3), updated_at = $3 WHERE id = ({pick}{lock}) RETURNING {JOB_COLUMNS}"
    );
    let mut tx = begin_write(db).await?;
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(worker_id)
        .bind(now + lease_ms)
        .bind(now)
        .fetch_optional(&mut *tx)
        .await?;
    let Some(row) = row else {
        tx.commit().await?;
        return Ok(None);
    };
    let job = JobRow::from_row(&row)?;
    append_status_event_in(
        &mut tx,
        db.backend,
        &job.id.to_string(),
        job.attempt,
        api::JobStatus::Running,
        None,
    )
    .await?;
    tx.commit().await?;
    let lease = Lease {
        job_id: job.id.to_string(),
        tenant_id: job.tenant_id.clone(),
        attempt: job.attempt,
        worker_id: worker_id.to_string(),
    };
    Ok(Some(Claim { job, lease }))
}

/// Renews the lease by `lease_ms` from now and reads the cancellation flag.
pub async fn heartbeat(db: &Db, lease: &Lease, lease_ms: i64) -> Result<Heartbeat, StoreError> {
    let now = now_ms();
    let row = sqlx::query(
        "UPDATE jobs SET lease_expires_at = $1 WHERE id = $2 AND attempt = $3 AND status = 'running' RETURNING cancel_requested",
    )
    .bind(now + lease_ms)
    .bind(&lease.job_id)
    .bind(lease.attempt)
    .fetch_optional(&db.pool)
    .await?;
    Ok(match row {
        Some(r) => Heartbeat::Held {
            cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
        },
        None => Heartbeat::Lost,
    })
}

/// Appends a progress event for the attempt and stores it as the job's current progress; answers
/// `None` (and writes nothing) when the attempt is stale.
pub async fn append_progress(
    db: &Db,
    lease: &Lease,
    progress: &api::Progress,
) -> Result<Option<i64>, StoreError> {
    let data = serde_json::to_string(progress)?;
    let mut tx = begin_write(db).await?;
    let held = sqlx::query(
        "UPDATE jobs SET progress = $1, updated_at = $2 WHERE id = $3 AND attempt = $4 AND status = 'running'",
    )
    .bind(&data)
    .bind(now_ms())
    .bind(&lease.job_id)
    .bind(lease.attempt)
    .execute(&mut *tx)
    .await?
    .rows_affected();
    if held != 1 {
        tx.rollback().await?;
        return Ok(None);
    }
    let seq = append_event_in(
        &mut tx,
        db.backend,
        &lease.job_id,
        lease.attempt,
        "progress",
        &data,
    )
    .await?;
    tx.commit().await?;
    Ok(Some(seq))
}

/// The job's state after an attempt ended with some outcome.
#[derive(Clone, Debug, PartialEq)]
pub struct EndState {
    pub status: api::JobStatus,
    pub error: Option<api::JobError>,
    /// The error's report as stored (the JSON text the solver wrote).
    pub error_report: Option<String>,
    /// When the job may be claimed again (for a job queued again).
    pub run_after: i64,
    /// Added to `attempts_max`: a released attempt does not count against the job.
    pub attempts_max_extra: i64,
}

/// The state `outcome` leaves the job in, at `now`, for an attempt numbered `attempt` of
/// `attempts_max`.
pub fn end_state_of(outcome: &Outcome, attempt: i64, attempts_max: i64, now: i64) -> EndState {
    let error = |code: &str, message: String| {
        Some(api::JobError {
            code: code.to_string(),
            message,
            report: None,
        })
    };
    let (status, error, error_report) = match outcome {
        Outcome::Succeeded { .. } => (api::JobStatus::Succeeded, None, None),
        Outcome::Failed {
            code,
            message,
            report,
        } => (
            api::JobStatus::Failed,
            Some(api::JobError {
                code: code.clone(),
                message: message.clone(),
                report: report.as_deref().and_then(|r| serde_json::from_str(r).ok()),
            }),
            report.clone(),
        ),
        Outcome::Cancelled => (
            api::JobStatus::Cancelled,
            error("cancelled", "the job was cancelled".to_string()),
            None,
        ),
        Outcome::Retry { code, message, .. } if attempt >= attempts_max => (
            api::JobStatus::Failed,
            error(
                code,
                format!("{message} (gave up after {attempt} attempts)"),
            ),
            None,
        ),
        Outcome::Retry { code, message, .. } => {
            (api::JobStatus::Queued, error(code, message.clone()), None)
        }
        Outcome::Release => (api::JobStatus::Queued, None, None),
    };
    let run_after = match outcome {
        Outcome::Retry { delay_ms, .. } => now + delay_ms,
        _ => now,
    };
    EndState {
        status,
        error,
        error_report,
        run_after,
        attempts_max_extra: i64::from(matches!(outcome, Outcome::Release)),
    }
}

/// Ends the attempt with `outcome` in one fenced transaction (status, artifact rows, status event,
/// webhook outbox entry). Answers false, writing nothing, when the attempt is stale.
pub async fn finish_attempt(db: &Db, lease: &Lease, outcome: &Outcome) -> Result<bool, StoreError> {
    let now = now_ms();
    let mut tx = begin_write(db).await?;
    let row = sqlx::query(
        "SELECT attempts_max, cancel_requested FROM jobs WHERE id = $1 AND attempt = $2 AND status = 'running'",
    )
    .bind(&lease.job_id)
    .bind(lease.attempt)
    .fetch_optional(&mut *tx)
    .await?;
    let Some(row) = row else {
        tx.rollback().await?;
        return Ok(false);
    };
    // A job the client cancelled never goes back to the queue, whatever else stopped the
    // attempt (the shutdown's grace running out, a transient failure).
    let cancel_requested = row.try_get::<i64, _>("cancel_requested")? != 0;
    let outcome = match outcome {
        Outcome::Release | Outcome::Retry { .. } if cancel_requested => &Outcome::Cancelled,
        outcome => outcome,
    };
    let end = end_state_of(outcome, lease.attempt, row.try_get("attempts_max")?, now);
    if !end_attempt_in(&mut tx, lease, &end, now).await? {
        tx.rollback().await?;
        return Ok(false);
    }
    if let Outcome::Succeeded {
        artifacts,
        verification,
    } = outcome
    {
        publish_artifacts_in(&mut tx, lease, artifacts).await?;
        sqlx::query("UPDATE jobs SET verification = $1 WHERE id = $2")
            .bind(verification)
            .bind(&lease.job_id)
            .execute(&mut *tx)
            .await?;
    }
    append_status_event_in(
        &mut tx,
        db.backend,
        &lease.job_id,
        lease.attempt,
        end.status,
        end.error.clone(),
    )
    .await?;
    if end.status.is_terminal() {
        crate::webhooks::enqueue_in(&mut tx, &lease.tenant_id, &lease.job_id).await?;
    }
    tx.commit().await?;
    Ok(true)
}

/// Writes the end state to the job row while the attempt still holds it; answers whether it did.
/// The progress is cleared: it described the attempt that just ended, which is neither the
/// finished job's state nor where the next attempt will be.
async fn end_attempt_in(
    tx: &mut Transaction<'static, Any>,
    lease: &Lease,
    end: &EndState,
    now: i64,
) -> Result<bool, StoreError> {
    let finished_at = end.status.is_terminal().then_some(now);
    let updated = sqlx::query(
        "UPDATE jobs SET status = $1, lease_owner = NULL, lease_expires_at = NULL, run_after = $2, updated_at = $3, finished_at = $4, \
         error_code = $5, error_message = $6, error_report = $7, attempts_max = attempts_max + $8, progress = NULL \
         WHERE id = $9 AND attempt = $10 AND status = 'running'",
    )
    .bind(end.status.name())
    .bind(end.run_after)
    .bind(now)
    .bind(finished_at)
    .bind(end.error.as_ref().map(|e| e.code.clone()))
    .bind(end.error.as_ref().map(|e| e.message.clone()))
    .bind(&end.error_report)
    .bind(end.attempts_max_extra)
    .bind(&lease.job_id)
    .bind(lease.attempt)
    .execute(&mut **tx)
    .await?
    .rows_affected();
    Ok(updated == 1)
}

/// Replaces the job's artifact rows by the attempt's.
async fn publish_artifacts_in(
    tx: &mut Transaction<'static, Any>,
    lease: &Lease,
    artifacts: &[ArtifactRow],
) -> Result<(), StoreError> {
    sqlx::query("DELETE FROM artifacts WHERE job_id = $1")
        .bind(&lease.job_id)
        .execute(&mut **tx)
        .await?;
    for a in artifacts {
        sqlx::query(
            "INSERT INTO artifacts (job_id, name, attempt, media_type, size_bytes, sha256, storage_key) VALUES ($1, $2, $3, $4, $5, $6, $7)",
        )
        .bind(&lease.job_id)
        .bind(&a.name)
        .bind(lease.attempt)
        .bind(&a.media_type)
        .bind(a.size_bytes)
        .bind(&a.sha256)
        .bind(&a.storage_key)
        .execute(&mut **tx)
        .await?;
    }
    Ok(())
}

/// What the API's cancel request did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CancelResult {
    NotFound,
    /// A queued job is now cancelled.
    Cancelled,
    /// A running job is flagged; its worker reads the flag within its cancel poll interval and
    /// stops the solver.
    Requested,
    /// Already terminal: nothing to do.
    AlreadyTerminal,
}

/// Cancels a queued job at once, or flags a running one for its worker.
pub async fn cancel_job(
    db: &Db,
    tenant_id: &str,
    job_id: &str,
) -> Result<CancelResult, StoreError> {
    let now = now_ms();
    let mut tx = begin_write(db).await?;
    let Some(job) = store::job_in(&mut *tx, tenant_id, job_id).await? else {
        return Ok(CancelResult::NotFound);
    };
    let result = match job.status {
        api::JobStatus::Queued => {
            sqlx::query(
                "UPDATE jobs SET status = 'cancelled', cancel_requested = 1, finished_at = $1, updated_at = $1, \
                 error_code = 'cancelled', error_message = 'the job was cancelled' WHERE id = $2 AND status = 'queued'",
            )
            .bind(now)
            .bind(job_id)
            .execute(&mut *tx)
            .await?;
            let error = api::JobError {
                code: "cancelled".into(),
                message: "the job was cancelled".into(),
                report: None,
            };
            append_status_event_in(
                &mut tx,
                db.backend,
                job_id,
                job.attempt,
                api::JobStatus::Cancelled,
                Some(error),
            )
            .await?;
            crate::webhooks::enqueue_in(&mut tx, tenant_id, job_id).await?;
            CancelResult::Cancelled
        }
        api::JobStatus::Running => {
            sqlx::query("UPDATE jobs SET cancel_requested = 1, updated_at = $1 WHERE id = $2")
                .bind(now)
                .bind(job_id)
                .execute(&mut *tx)
                .await?;
            CancelResult::Requested
        }
        api::JobStatus::Succeeded | api::JobStatus::Failed | api::JobStatus::Cancelled => {
            CancelResult::AlreadyTerminal
        }
    };
    tx.commit().await?;
    Ok(result)
}

/// Ends running jobs whose lease expired and that must not run again: attempts used up (failed)
/// or cancellation requested (cancelled). Answers how many it ended.
pub async fn reap_expired_jobs(db: &Db) -> Result<usize, StoreError> {
    let now = now_ms();
    let rows = sqlx::query(
        "SELECT id, tenant_id, attempt, cancel_requested FROM jobs WHERE status = 'running' AND lease_expires_at < $1 \
         AND (attempt >= attempts_max OR cancel_requested = 1) LIMIT 100",
    )
    .bind(now)
    .fetch_all(&db.pool)
    .await?;
    let mut reaped = 0;
    for row in rows {
        let lease = Lease {
            job_id: row.try_get("id")?,
            tenant_id: row.try_get("tenant_id")?,
            attempt: row.try_get("attempt")?,
            worker_id: String::new(),
        };
        let outcome = if row.try_get::<i64, _>("cancel_requested")? != 0 {
            Outcome::Cancelled
        } else {
            Outcome::Failed {
                code: "worker_lost".into(),
                message: format!(
                    "the worker running attempt {} stopped answering and no attempts are left",
                    lease.attempt
                ),
                report: None,
            }
        };
        if finish_attempt(db, &lease, &outcome).await? {
            reaped += 1;
        }
    }
    Ok(reaped)
}
