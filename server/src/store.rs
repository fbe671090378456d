//! The tenant-scoped job store: tenants and API keys, jobs, the per-job event log and artifact rows.
//!
//! Every query that reads or changes a job takes the tenant id, so a job of another tenant is
//! simply not found. Queue transitions (claim, heartbeat, completion) live in `queue`.

use anyhow::Context;
use base64::Engine;
use sha2::{Digest, Sha256};
use sqlx::any::AnyRow;
use sqlx::{Any, Row, Transaction};

use crate::db::{Backend, Db, now_ms};

/// A tenant as the HTTP layer sees it after authentication.
#[derive(Clone, Debug)]
pub struct Tenant {
    pub id: String,
    pub name: String,
    pub webhook_url: Option<String>,
    pub webhook_secret: String,
    pub running_max: Option<i64>,
}

/// One job row.
#[derive(Clone, Debug)]
pub struct JobRow {
    pub id: String,
    pub tenant_id: String,
    pub status: String,
    pub params: String,
    pub mesh_key: String,
    pub mesh_file_name: Option<String>,
    pub mesh_size: i64,
    pub mesh_sha256: String,
    pub mesh_vertices: i64,
    pub mesh_faces: i64,
    pub webhook_url: Option<String>,
    pub attempt: i64,
    pub attempts_max: i64,
    pub run_after: i64,
    pub lease_owner: Option<String>,
    pub lease_expires_at: Option<i64>,
    pub cancel_requested: bool,
    pub progress: Option<String>,
    pub error_code: Option<String>,
    pub error_message: Option<String>,
    pub error_report: Option<String>,
    pub event_seq: i64,
    pub created_at: i64,
    pub updated_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
}

pub const JOB_COLUMNS: &str = "id, tenant_id, status, params, mesh_key, mesh_file_name, mesh_size, mesh_sha256, mesh_vertices, mesh_faces, \
     webhook_url, attempt, attempts_max, run_after, lease_owner, lease_expires_at, cancel_requested, progress, error_code, \
     error_message, error_report, event_seq, created_at, updated_at, started_at, finished_at";

impl JobRow {
    /// By hand rather than `sqlx::FromRow`: `cancel_requested` is an integer column on both
    /// databases (one schema for SQLite and PostgreSQL) and a `bool` here.
    pub fn from_row(row: &AnyRow) -> Result<JobRow, sqlx::Error> {
        Ok(JobRow {
            id: row.try_get("id")?,
            tenant_id: row.try_get("tenant_id")?,
            status: row.try_get("status")?,
            params: row.try_get("params")?,
            mesh_key: row.try_get("mesh_key")?,
            mesh_file_name: row.try_get("mesh_file_name")?,
            mesh_size: row.try_get("mesh_size")?,
            mesh_sha256: row.try_get("mesh_sha256")?,
            mesh_vertices: row.try_get("mesh_vertices")?,
            mesh_faces: row.try_get("mesh_faces")?,
            webhook_url: row.try_get("webhook_url")?,
            attempt: row.try_get("attempt")?,
            attempts_max: row.try_get("attempts_max")?,
            run_after: row.try_get("run_after")?,
            lease_owner: row.try_get("lease_owner")?,
            lease_expires_at: row.try_get("lease_expires_at")?,
            cancel_requested: row.try_get::<i64, _>("cancel_requested")? != 0,
            progress: row.try_get("progress")?,
            error_code: row.try_get("error_code")?,
            error_message: row.try_get("error_message")?,
            error_report: row.try_get("error_report")?,
            event_seq: row.try_get("event_seq")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
            started_at: row.try_get("started_at")?,
            finished_at: row.try_get("finished_at")?,
        })
    }
}

/// One published artifact row.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ArtifactRow {
    pub name: String,
    pub attempt: i64,
    pub media_type: String,
    pub size_bytes: i64,
    pub sha256: String,
    pub storage_key: String,
}

/// One entry of a job's event log.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct EventRow {
    pub seq: i64,
    pub attempt: i64,
    pub kind: String,
    pub data: String,
}

/// What a new job needs; the mesh is already stored at `mesh_key`.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub id: String,
    pub tenant_id: String,
    pub params: String,
    pub mesh_key: String,
    pub mesh_file_name: Option<String>,
    pub mesh_size: i64,
    pub mesh_sha256: String,
    pub mesh_vertices: i64,
    pub mesh_faces: i64,
    pub webhook_url: Option<String>,
    pub attempts_max: i64,
}

/// Outcome of claiming an idempotency key before a submission is processed.
#[derive(Clone, Debug, PartialEq)]
pub enum IdempotencyClaim {
    /// The key is new and now reserved for this request.
    Reserved,
    /// The same request was already accepted as this job.
    Existing(String),
    /// The key was used with a different request body.
    Mismatch,
    /// The first request with this key is still being processed.
    InFlight,
}

/// The hex sha256 of an API key, as stored. A fast hash suffices because keys carry 256 random
/// bits: there is no dictionary to attack, so a slow password hash would only cost latency, and a
/// deterministic hash lets the key be found with one indexed lookup.
pub fn key_hash(key: &str) -> String {
    hex::encode(Sha256::digest(key.as_bytes()))
}

fn random_token(bytes: usize) -> String {
    let mut buf = vec![0u8; bytes];
    rand::fill(&mut buf[..]);
    base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(&buf)
}

/// Opens a write transaction: `BEGIN IMMEDIATE` on SQLite (take the single writer lock up front
/// so a read-then-write transaction never fails to upgrade), a plain transaction on PostgreSQL.
pub async fn begin_write(db: &Db) -> Result<Transaction<'static, Any>, sqlx::Error> {
    match db.backend {
        Backend::Sqlite => db.pool.begin_with("BEGIN IMMEDIATE").await,
        Backend::Postgres => db.pool.begin().await,
    }
}

fn tenant_of(row: &AnyRow) -> Result<Tenant, sqlx::Error> {
    Ok(Tenant {
        id: row.try_get("id")?,
        name: row.try_get("name")?,
        webhook_url: row.try_get("webhook_url")?,
        webhook_secret: row.try_get("webhook_secret")?,
        running_max: row.try_get("running_max")?,
    })
}

pub async fn tenant_count(db: &Db) -> anyhow::Result<i64> {
    let row = sqlx::query("SELECT COUNT(*) AS n FROM tenants")
        .fetch_one(&db.pool)
        .await?;
    Ok(row.try_get("n")?)
}

/// The tenant named `name`, created when missing.
pub async fn ensure_tenant(db: &Db, name: &str) -> anyhow::Result<Tenant> {
    let id = uuid::Uuid::now_v7().to_string();
    let secret = format!(
        "whsec_{}",
        base64::engine::general_purpose::STANDARD.encode(rand::random::<[u8; 24]>())
    );
    sqlx::query("INSERT INTO tenants (id, name, webhook_secret, created_at) VALUES ($1, $2, $3, $4) ON CONFLICT (name) DO NOTHING")
        .bind(&id)
        .bind(name)
        .bind(&secret)
        .bind(now_ms())
        .execute(&db.pool)
        .await?;
    let row = sqlx::query(
        "SELECT id, name, webhook_url, webhook_secret, running_max FROM tenants WHERE name = $1",
    )
    .bind(name)
    .fetch_one(&db.pool)
    .await?;
    Ok(tenant_of(&row)?)
}

/// Sets a tenant's webhook URL (terminal job states are posted there unless the job names its own).
pub async fn set_tenant_webhook(db: &Db, tenant_id: &str, url: Option<&str>) -> anyhow::Result<()> {
    sqlx::query("UPDATE tenants SET webhook_url = $1 WHERE id = $2")
        .bind(url)
        .bind(tenant_id)
        .execute(&db.pool)
        .await?;
    Ok(())
}

/// Creates a new API key for the tenant named `name` (creating the tenant if needed) and answers
/// the key; only its hash is stored.
pub async fn create_api_key(db: &Db, tenant_name: &str) -> anyhow::Result<String> {
    let tenant = ensure_tenant(db, tenant_name).await?;
    let key = format!("ak_{}", random_token(32));
    sqlx::query("INSERT INTO api_keys (key_hash, tenant_id, created_at) VALUES ($1, $2, $3)")
        .bind(key_hash(&key))
        .bind(&tenant.id)
        .bind(now_ms())
        .execute(&db.pool)
        .await?;
    Ok(key)
}

pub async fn tenant_by_key(db: &Db, key: &str) -> anyhow::Result<Option<Tenant>> {
    let row = sqlx::query(
        "SELECT t.id, t.name, t.webhook_url, t.webhook_secret, t.running_max FROM api_keys k JOIN tenants t ON t.id = k.tenant_id WHERE k.key_hash = $1",
    )
    .bind(key_hash(key))
    .fetch_optional(&db.pool)
    .await?;
    row.as_ref()
        .map(tenant_of)
        .transpose()
        .context("bad tenant row")
}

/// Reserves `key` for a request whose body hashes to `request_sha256`.
pub async fn claim_idempotency_key(
    db: &Db,
    tenant_id: &str,
    key: &str,
    request_sha256: &str,
) -> anyhow::Result<IdempotencyClaim> {
    let inserted = sqlx::query(
        "INSERT INTO idempotency_keys (tenant_id, key, request_sha256, created_at) VALUES ($1, $2, $3, $4) ON CONFLICT (tenant_id, key) DO NOTHING",
    )
    .bind(tenant_id)
    .bind(key)
    .bind(request_sha256)
    .bind(now_ms())
    .execute(&db.pool)
    .await?
    .rows_affected();
    if inserted == 1 {
        return Ok(IdempotencyClaim::Reserved);
    }
    let row = sqlx::query(
        "SELECT request_sha256, job_id FROM idempotency_keys WHERE tenant_id = $1 AND key = $2",
    )
    .bind(tenant_id)
    .bind(key)
    .fetch_one(&db.pool)
    .await?;
    let stored: String = row.try_get("request_sha256")?;
    let job_id: Option<String> = row.try_get("job_id")?;
    Ok(match (stored == request_sha256, job_id) {
        (false, _) => IdempotencyClaim::Mismatch,
        (true, Some(id)) => IdempotencyClaim::Existing(id),
        (true, None) => IdempotencyClaim::InFlight,
    })
}

/// The tenant's job that `key` was bound to, if any.
pub async fn job_id_by_idempotency_key(
    db: &Db,
    tenant_id: &str,
    key: &str,
) -> anyhow::Result<Option<String>> {
    let row = sqlx::query(
        "SELECT job_id FROM idempotency_keys WHERE tenant_id = $1 AND key = $2 AND job_id IS NOT NULL",
    )
    .bind(tenant_id)
    .bind(key)
    .fetch_optional(&db.pool)
    .await?;
    Ok(row.map(|r| r.try_get("job_id")).transpose()?)
}

/// Frees a reserved key whose request was rejected, so the client can retry with a fixed body.
pub async fn release_idempotency_key(db: &Db, tenant_id: &str, key: &str) -> anyhow::Result<()> {
    sqlx::query(
        "DELETE FROM idempotency_keys WHERE tenant_id = $1 AND key = $2 AND job_id IS NULL",
    )
    .bind(tenant_id)
    .bind(key)
    .execute(&db.pool)
    .await?;
    Ok(())
}

/// Appends an event inside `tx` without fencing (callers fence by the status update they just
/// made in the same transaction) and answers its sequence number.
pub async fn append_event_in(
    tx: &mut Transaction<'static, Any>,
    backend: Backend,
    job_id: &str,
    attempt: i64,
    kind: &str,
    data: &str,
) -> Result<i64, sqlx::Error> {
    let row =
        sqlx::query("UPDATE jobs SET event_seq = event_seq + 1 WHERE id = $1 RETURNING event_seq")
            .bind(job_id)
            .fetch_one(&mut **tx)
            .await?;
    let seq: i64 = row.try_get("event_seq")?;
    sqlx::query("INSERT INTO job_events (job_id, seq, attempt, kind, data, created_at) VALUES ($1, $2, $3, $4, $5, $6)")
        .bind(job_id)
        .bind(seq)
        .bind(attempt)
        .bind(kind)
        .bind(data)
        .bind(now_ms())
        .execute(&mut **tx)
        .await?;
    notify_in(tx, backend, job_id).await?;
    Ok(seq)
}

/// On PostgreSQL, a NOTIFY (delivered at commit) that tells other processes the job's log grew.
/// It is only a hint: readers always read the table after their last seen id.
pub async fn notify_in(
    tx: &mut Transaction<'static, Any>,
    backend: Backend,
    job_id: &str,
) -> Result<(), sqlx::Error> {
    if backend == Backend::Postgres {
        sqlx::query("SELECT 1 AS n FROM pg_notify('auxetic_events', $1)")
            .bind(job_id)
            .execute(&mut **tx)
            .await?;
    }
    Ok(())
}

/// Inserts a queued job (and binds the idempotency key to it) in one transaction.
pub async fn insert_job(
    db: &Db,
    job: &NewJob,
    idempotency_key: Option<&str>,
) -> anyhow::Result<JobRow> {
    let now = now_ms();
    let mut tx = begin_write(db).await?;
    sqlx::query(
        "INSERT INTO jobs (id, tenant_id, status, params, mesh_key, mesh_file_name, mesh_size, mesh_sha256, mesh_vertices, mesh_faces, \
         webhook_url, attempt, attempts_max, run_after, created_at, updated_at) \
         VALUES ($1, $2, 'queued', $3, $4, $5, $6, $7, $8, $9, $10, 0, $11, $12, $12, $12)",
    )
    .bind(&job.id)
    .bind(&job.tenant_id)
    .bind(&job.params)
    .bind(&job.mesh_key)
    .bind(&job.mesh_file_name)
    .bind(job.mesh_size)
    .bind(&job.mesh_sha256)
    .bind(job.mesh_vertices)
    .bind(job.mesh_faces)
    .bind(&job.webhook_url)
    .bind(job.attempts_max)
    .bind(now)
    .execute(&mut *tx)
    .await?;
    let data = serde_json::to_string(&api::StatusEvent {
        status: api::JobStatus::Queued,
        attempt: 0,
        error: None,
    })?;
    append_event_in(&mut tx, db.backend, &job.id, 0, "status", &data).await?;
    if let Some(key) = idempotency_key {
        sqlx::query("UPDATE idempotency_keys SET job_id = $1 WHERE tenant_id = $2 AND key = $3")
            .bind(&job.id)
            .bind(&job.tenant_id)
            .bind(key)
            .execute(&mut *tx)
            .await?;
    }
    if db.backend == Backend::Postgres {
        sqlx::query("SELECT 1 AS n FROM pg_notify('auxetic_jobs', $1)")
            .bind(&job.id)
            .execute(&mut *tx)
            .await?;
    }
    tx.commit().await?;
    job_by_id(db, &job.tenant_id, &job.id)
        .await?
        .context("inserted job vanished")
}

pub async fn job_by_id(db: &Db, tenant_id: &str, id: &str) -> anyhow::Result<Option<JobRow>> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1 AND tenant_id = $2");
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .bind(tenant_id)
        .fetch_optional(&db.pool)
        .await?;
    Ok(row.as_ref().map(JobRow::from_row).transpose()?)
}

/// A page of the tenant's jobs, newest first, strictly after the cursor `(created_at, id)`.
pub async fn list_jobs(
    db: &Db,
    tenant_id: &str,
    status: Option<&str>,
    after: Option<(i64, String)>,
    limit: i64,
) -> anyhow::Result<Vec<JobRow>> {
    let (cursor_ms, cursor_id) = after.unwrap_or((i64::MAX, String::new()));
    let has_cursor = cursor_ms != i64::MAX;
    let sql = format!(
        "SELECT {JOB_COLUMNS} FROM jobs WHERE tenant_id = $1 AND ($2 = '' OR status = $2) \
         AND ($3 = 0 OR created_at < $4 OR (created_at = $4 AND id < $5)) ORDER BY created_at DESC, id DESC LIMIT $6"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(tenant_id)
        .bind(status.unwrap_or(""))
        .bind(has_cursor as i64)
        .bind(cursor_ms)
        .bind(cursor_id)
        .bind(limit)
        .fetch_all(&db.pool)
        .await?;
    Ok(rows
        .iter()
        .map(JobRow::from_row)
        .collect::<Result<_, _>>()?)
}

pub async fn artifacts_of(db: &Db, job_id: &str) -> anyhow::Result<Vec<ArtifactRow>> {
    Ok(sqlx::query_as("SELECT name, attempt, media_type, size_bytes, sha256, storage_key FROM artifacts WHERE job_id = $1 ORDER BY name")
        .bind(job_id)
        .fetch_all(&db.pool)
        .await?)
}

/// The events of a job after `after_seq`, oldest first.
pub async fn events_after(
    db: &Db,
    job_id: &str,
    after_seq: i64,
    limit: i64,
) -> anyhow::Result<Vec<EventRow>> {
    Ok(sqlx::query_as("SELECT seq, attempt, kind, data FROM job_events WHERE job_id = $1 AND seq > $2 ORDER BY seq LIMIT $3")
        .bind(job_id)
        .bind(after_seq)
        .bind(limit)
        .fetch_all(&db.pool)
        .await?)
}

/// How many of the tenant's jobs are running now (for the per-tenant limit).
pub async fn active_job_count(db: &Db, tenant_id: &str) -> anyhow::Result<i64> {
    let row = sqlx::query(
        "SELECT COUNT(*) AS n FROM jobs WHERE tenant_id = $1 AND status IN ('queued', 'running')",
    )
    .bind(tenant_id)
    .fetch_one(&db.pool)
    .await?;
    Ok(row.try_get("n")?)
}

/// Jobs per status over all tenants (for `/metrics`).
pub async fn job_counts(db: &Db) -> anyhow::Result<Vec<(String, i64)>> {
    let rows =
        sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status ORDER BY status")
            .fetch_all(&db.pool)
            .await?;
    rows.iter()
        .map(|r| Ok((r.try_get("status")?, r.try_get("n")?)))
        .collect()
}

/// Removes a terminal or queued job with its events and artifact rows; answers the storage keys
/// to delete (mesh and artifacts), or `None` when the job is running (it must be cancelled first).
pub async fn delete_job(db: &Db, tenant_id: &str, id: &str) -> anyhow::Result<Option<Vec<String>>> {
    let mut tx = begin_write(db).await?;
    let row = sqlx::query("SELECT status, mesh_key FROM jobs WHERE id = $1 AND tenant_id = $2")
        .bind(id)
        .bind(tenant_id)
        .fetch_optional(&mut *tx)
        .await?;
    let Some(row) = row else {
        return Ok(Some(Vec::new()));
    };
    let status: String = row.try_get("status")?;
    if status == "running" {
        return Ok(None);
    }
    let mut keys = vec![row.try_get::<String, _>("mesh_key")?];
    let artifact_rows = sqlx::query("SELECT storage_key FROM artifacts WHERE job_id = $1")
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
    for r in &artifact_rows {
        keys.push(r.try_get("storage_key")?);
    }
    sqlx::query("DELETE FROM artifacts WHERE job_id = $1")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    sqlx::query("DELETE FROM job_events WHERE job_id = $1")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    sqlx::query("DELETE FROM idempotency_keys WHERE job_id = $1")
        .bind(id)
        .execute(&mut *tx)
        .await?;
    sqlx::query("DELETE FROM jobs WHERE id = $1 AND tenant_id = $2")
        .bind(id)
        .bind(tenant_id)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    Ok(Some(keys))
}
