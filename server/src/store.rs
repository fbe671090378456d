//! The tenant-scoped job store: tenants and API keys, jobs, the per-job event log and artifact rows.
//!
//! Every query that reads or changes a job takes the tenant id, so a job of another tenant is
//! simply not found. Rows are decoded into typed values here, once: the rest of the server sees
//! an `api::JobStatus`, never the stored text, and the JSON columns (parameters, progress,
//! verification, failure report) as their types. Queue transitions (claim, heartbeat, completion)
//! live in `queue`.

use base64::Engine;
use sha2::{Digest, Sha256};
use sqlx::any::{AnyRow, AnyTypeInfo, AnyValueRef};
use sqlx::{Any, Executor, Row, Transaction};
use uuid::Uuid;

use crate::db::{Backend, Db, now_ms};

/// Why a store operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The database could not run a statement, or a column did not decode.
    #[error("database error: {0}")]
    Database(sqlx::Error),
    /// A job row holds a status this version does not know (written by a newer version, or by
    /// hand): reported as such rather than read as some other status.
    #[error("a stored job has the unknown status {0:?}")]
    UnknownStatus(String),
    /// A job row's id is not a UUID (written by hand, or corrupted).
    #[error("a stored job has the id {0:?}, which is not a UUID")]
    JobId(String),
    /// A job row holds an input kind this version does not know.
    #[error("a stored job has the unknown input kind {0:?}")]
    UnknownInputKind(String),
    /// A value could not be serialised for storage.
    #[error("cannot serialise a stored value: {0}")]
    Serialise(#[from] serde_json::Error),
    /// A JSON column does not hold its type (written by another version, or by hand).
    #[error("the stored `{column}` does not decode: {source}")]
    Column {
        column: &'static str,
        #[source]
        source: serde_json::Error,
    },
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        // The status decoder's own error comes back wrapped by the driver; unwrap it so callers
        // can tell a bad row from a failing database.
        if let sqlx::Error::ColumnDecode { source, .. } = &e
            && let Some(UnknownStatus(name)) = source.downcast_ref::<UnknownStatus>()
        {
            return StoreError::UnknownStatus(name.clone());
        }
        StoreError::Database(e)
    }
}

/// The decode error of a status column whose text names no [`api::JobStatus`].
#[derive(Debug, thiserror::Error)]
#[error("unknown job status {0:?}")]
pub struct UnknownStatus(pub String);

/// A job status as stored: its stable name in a TEXT column. Decoding an unknown name is an
/// error ([`UnknownStatus`]), never a default.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StoredStatus(pub api::JobStatus);

impl sqlx::Type<Any> for StoredStatus {
    fn type_info() -> AnyTypeInfo {
        <String as sqlx::Type<Any>>::type_info()
    }

    fn compatible(ty: &AnyTypeInfo) -> bool {
        <String as sqlx::Type<Any>>::compatible(ty)
    }
}

impl<'r> sqlx::Decode<'r, Any> for StoredStatus {
    fn decode(value: AnyValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        let name = <String as sqlx::Decode<'r, Any>>::decode(value)?;
        match api::JobStatus::from_name(&name) {
            Some(status) => Ok(StoredStatus(status)),
            None => Err(Box::new(UnknownStatus(name))),
        }
    }
}

/// What a job's stored input is (`input_kind` column): a mesh file, or a tube description
/// from which the solver builds the mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    Mesh,
    Tube,
}

impl InputKind {
    pub fn name(self) -> &'static str {
        match self {
            InputKind::Mesh => "mesh",
            InputKind::Tube => "tube",
        }
    }

    pub fn from_name(name: &str) -> Option<InputKind> {
        [InputKind::Mesh, InputKind::Tube]
            .into_iter()
            .find(|k| k.name() == name)
    }

    /// The solver's view of an input of this kind.
    pub fn source<'a>(
        self,
        bytes: &'a [u8],
        file_name: Option<&'a str>,
    ) -> solver::pipeline::Source<'a> {
        match self {
            InputKind::Mesh => solver::pipeline::Source::Mesh { bytes, file_name },
            InputKind::Tube => solver::pipeline::Source::Tube(bytes),
        }
    }
}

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
    /// Stored as its hyphenated text; a row whose id is not a UUID does not decode.
    pub id: Uuid,
    pub tenant_id: String,
    pub status: api::JobStatus,
    pub params: api::DesignParams,
    pub input_kind: InputKind,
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
    /// The running attempt's latest progress; none while queued and once the job ended.
    pub progress: Option<api::Progress>,
    pub error_code: Option<String>,
    pub error_message: Option<String>,
    /// For an infeasible surface, the whole `analysis.json`.
    pub error_report: Option<serde_json::Value>,
    /// Once the job has succeeded.
    pub verification: Option<api::Verification>,
    pub event_seq: i64,
    pub created_at: i64,
    pub updated_at: i64,
    pub started_at: Option<i64>,
    pub finished_at: Option<i64>,
}

pub const JOB_COLUMNS: &str = "id, tenant_id, status, params, input_kind, mesh_key, mesh_file_name, mesh_size, mesh_sha256, mesh_vertices, mesh_faces, \
     webhook_url, attempt, attempts_max, run_after, lease_owner, lease_expires_at, cancel_requested, progress, error_code, \
     error_message, error_report, verification, event_seq, created_at, updated_at, started_at, finished_at";

impl JobRow {
    /// By hand rather than `sqlx::FromRow`: `cancel_requested` is an integer column on both
    /// databases (one schema for SQLite and PostgreSQL) and a `bool` here.
    pub fn from_row(row: &AnyRow) -> Result<JobRow, StoreError> {
        let kind: String = row.try_get("input_kind")?;
        Ok(JobRow {
            input_kind: InputKind::from_name(&kind).ok_or(StoreError::UnknownInputKind(kind))?,
            id: {
                let text: String = row.try_get("id")?;
                text.parse().map_err(|_| StoreError::JobId(text))?
            },
            tenant_id: row.try_get("tenant_id")?,
            status: row.try_get::<StoredStatus, _>("status")?.0,
            params: json_column(row, "params")?,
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
            progress: json_column(row, "progress")?,
            error_code: row.try_get("error_code")?,
            error_message: row.try_get("error_message")?,
            error_report: json_column(row, "error_report")?,
            verification: json_column(row, "verification")?,
            event_seq: row.try_get("event_seq")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
            started_at: row.try_get("started_at")?,
            finished_at: row.try_get("finished_at")?,
        })
    }
}

/// A JSON column decoded into its type; NULL is JSON's `null`, so it decodes into an `Option`
/// as `None` and into anything else as an error.
fn json_column<T: serde::de::DeserializeOwned>(
    row: &AnyRow,
    column: &'static str,
) -> Result<T, StoreError> {
    let text: Option<String> = row.try_get(column)?;
    serde_json::from_str(text.as_deref().unwrap_or("null"))
        .map_err(|source| StoreError::Column { column, source })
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

/// What a new job needs; the input (mesh or tube description) is already stored at `mesh_key`.
#[derive(Clone, Debug)]
pub struct NewJob {
    pub id: String,
    pub tenant_id: String,
    pub params: String,
    pub input_kind: InputKind,
    pub mesh_key: String,
    pub mesh_file_name: Option<String>,
    pub mesh_size: i64,
    pub mesh_sha256: String,
    pub mesh_vertices: i64,
    pub mesh_faces: i64,
    pub webhook_url: Option<String>,
    pub attempts_max: i64,
}

/// An `Idempotency-Key` and the hash of the request body it came with.
#[derive(Clone, Copy, Debug)]
pub struct IdempotencyKey<'a> {
    pub key: &'a str,
    pub request_sha256: &'a str,
}

/// What an idempotency key is already bound to.
#[derive(Clone, Debug, PartialEq)]
pub enum KeyBinding {
    /// The same request was accepted as this job.
    Job(String),
    /// The key was used with a different request body.
    OtherRequest,
}

/// What a submission did.
#[derive(Clone, Debug)]
pub enum Submitted {
    /// The job is queued.
    Queued(Box<JobRow>),
    /// The idempotency key was already bound (by an earlier or a concurrent request); nothing
    /// was inserted.
    Bound(KeyBinding),
    /// The tenant already has `active` queued or running jobs, its limit; nothing was inserted.
    TenantFull { active: i64 },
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
pub async fn begin_write(db: &Db) -> Result<Transaction<'static, Any>, StoreError> {
    Ok(match db.backend {
        Backend::Sqlite => db.pool.begin_with("BEGIN IMMEDIATE").await?,
        Backend::Postgres => db.pool.begin().await?,
    })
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

pub async fn tenant_count(db: &Db) -> Result<i64, StoreError> {
    let row = sqlx::query("SELECT COUNT(*) AS n FROM tenants")
        .fetch_one(&db.pool)
        .await?;
    Ok(row.try_get("n")?)
}

/// The tenant named `name`, created when missing.
pub async fn ensure_tenant(db: &Db, name: &str) -> Result<Tenant, StoreError> {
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
pub async fn set_tenant_webhook(
    db: &Db,
    tenant_id: &str,
    url: Option<&str>,
) -> Result<(), StoreError> {
    sqlx::query("UPDATE tenants SET webhook_url = $1 WHERE id = $2")
        .bind(url)
        .bind(tenant_id)
        .execute(&db.pool)
        .await?;
    Ok(())
}

/// Creates a new API key for the tenant named `name` (creating the tenant if needed) and answers
/// the key; only its hash is stored.
pub async fn create_api_key(db: &Db, tenant_name: &str) -> Result<String, StoreError> {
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

pub async fn tenant_by_key(db: &Db, key: &str) -> Result<Option<Tenant>, StoreError> {
    let row = sqlx::query(
        "SELECT t.id, t.name, t.webhook_url, t.webhook_secret, t.running_max FROM api_keys k JOIN tenants t ON t.id = k.tenant_id WHERE k.key_hash = $1",
    )
    .bind(key_hash(key))
    .fetch_optional(&db.pool)
    .await?;
    Ok(row.as_ref().map(tenant_of).transpose()?)
}

/// What `key` of the tenant is bound to, if it is bound to a job: that job when the request
/// hashes alike, else [`KeyBinding::OtherRequest`].
pub async fn key_binding<'e>(
    conn: impl Executor<'e, Database = Any>,
    tenant_id: &str,
    key: IdempotencyKey<'_>,
) -> Result<Option<KeyBinding>, StoreError> {
    let row = sqlx::query(
        "SELECT request_sha256, job_id FROM idempotency_keys WHERE tenant_id = $1 AND key = $2 AND job_id IS NOT NULL",
    )
    .bind(tenant_id)
    .bind(key.key)
    .fetch_optional(conn)
    .await?;
    let Some(row) = row else {
        return Ok(None);
    };
    let stored: String = row.try_get("request_sha256")?;
    Ok(Some(if stored == key.request_sha256 {
        KeyBinding::Job(row.try_get("job_id")?)
    } else {
        KeyBinding::OtherRequest
    }))
}

/// The tenant's job that `key` was bound to, if any.
pub async fn job_id_by_idempotency_key(
    db: &Db,
    tenant_id: &str,
    key: &str,
) -> Result<Option<String>, StoreError> {
    let row = sqlx::query(
        "SELECT job_id FROM idempotency_keys WHERE tenant_id = $1 AND key = $2 AND job_id IS NOT NULL",
    )
    .bind(tenant_id)
    .bind(key)
    .fetch_optional(&db.pool)
    .await?;
    Ok(row.map(|r| r.try_get("job_id")).transpose()?)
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
) -> Result<i64, StoreError> {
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

/// Appends the `status` event that says the job is now `status` (with its error) inside `tx`.
pub async fn append_status_event_in(
    tx: &mut Transaction<'static, Any>,
    backend: Backend,
    job_id: &str,
    attempt: i64,
    status: api::JobStatus,
    error: Option<api::JobError>,
) -> Result<i64, StoreError> {
    let data = serde_json::to_string(&api::StatusEvent {
        status,
        attempt: attempt.clamp(0, u32::MAX as i64) as u32,
        error,
    })?;
    append_event_in(tx, backend, job_id, attempt, "status", &data).await
}

/// On PostgreSQL, a NOTIFY (delivered at commit) that tells other processes the job's log grew.
/// It is only a hint: readers always read the table after their last seen id.
pub async fn notify_in(
    tx: &mut Transaction<'static, Any>,
    backend: Backend,
    job_id: &str,
) -> Result<(), StoreError> {
    if backend == Backend::Postgres {
        sqlx::query("SELECT 1 AS n FROM pg_notify('auxetic_events', $1)")
            .bind(job_id)
            .execute(&mut **tx)
            .await?;
    }
    Ok(())
}

/// Queues a job, binding its idempotency key to it, in one transaction that first takes the
/// tenant's lock and then checks the key and the tenant's limit of `active_jobs_max` queued or
/// running jobs. Nothing is written before the request has passed every check, so a request
/// that dies on the way (a client that hangs up, a killed process) leaves no trace, and a retry
/// with the same key starts afresh.
pub async fn submit_job(
    db: &Db,
    job: &NewJob,
    idempotency_key: Option<IdempotencyKey<'_>>,
    active_jobs_max: i64,
) -> Result<Submitted, StoreError> {
    let now = now_ms();
    let mut tx = begin_write(db).await?;
    // SQLite's BEGIN IMMEDIATE already holds the one writer lock; on PostgreSQL the tenant's
    // row lock makes the tenant's submissions take turns between the count and the insert.
    // `NO KEY UPDATE` is the FOR UPDATE that leaves foreign-key checks alone, so a worker
    // writing the tenant's webhook outbox row meanwhile does not wait for it.
    if db.backend == Backend::Postgres {
        sqlx::query("SELECT id FROM tenants WHERE id = $1 FOR NO KEY UPDATE")
            .bind(&job.tenant_id)
            .fetch_optional(&mut *tx)
            .await?;
    }
    if let Some(key) = idempotency_key {
        // A key row without a job is a claim left by an older version of the service, which
        // claimed keys before the input check: no job was made, so it is taken over.
        let bound = sqlx::query(
            "INSERT INTO idempotency_keys (tenant_id, key, request_sha256, job_id, created_at) VALUES ($1, $2, $3, $4, $5) \
             ON CONFLICT (tenant_id, key) DO UPDATE SET request_sha256 = excluded.request_sha256, job_id = excluded.job_id, \
             created_at = excluded.created_at WHERE idempotency_keys.job_id IS NULL",
        )
        .bind(&job.tenant_id)
        .bind(key.key)
        .bind(key.request_sha256)
        .bind(&job.id)
        .bind(now)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if bound == 0 {
            let binding = key_binding(&mut *tx, &job.tenant_id, key).await?;
            tx.rollback().await?;
            return Ok(Submitted::Bound(
                binding.unwrap_or(KeyBinding::OtherRequest),
            ));
        }
    }
    let active = active_job_count(&mut *tx, &job.tenant_id).await?;
    if active >= active_jobs_max {
        tx.rollback().await?;
        return Ok(Submitted::TenantFull { active });
    }
    sqlx::query(
        "INSERT INTO jobs (id, tenant_id, status, params, mesh_key, mesh_file_name, mesh_size, mesh_sha256, mesh_vertices, mesh_faces, \
         webhook_url, attempt, attempts_max, run_after, created_at, updated_at, input_kind) \
         VALUES ($1, $2, 'queued', $3, $4, $5, $6, $7, $8, $9, $10, 0, $11, $12, $12, $12, $13)",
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
    .bind(job.input_kind.name())
    .execute(&mut *tx)
    .await?;
    append_status_event_in(
        &mut tx,
        db.backend,
        &job.id,
        0,
        api::JobStatus::Queued,
        None,
    )
    .await?;
    if db.backend == Backend::Postgres {
        sqlx::query("SELECT 1 AS n FROM pg_notify('auxetic_jobs', $1)")
            .bind(&job.id)
            .execute(&mut *tx)
            .await?;
    }
    let row = job_in(&mut *tx, &job.tenant_id, &job.id)
        .await?
        .ok_or(StoreError::Database(sqlx::Error::RowNotFound))?;
    tx.commit().await?;
    Ok(Submitted::Queued(Box::new(row)))
}

/// The tenant's job `id`, read through `conn` (the pool, or a transaction's connection).
pub async fn job_in<'e>(
    conn: impl Executor<'e, Database = Any>,
    tenant_id: &str,
    id: &str,
) -> Result<Option<JobRow>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1 AND tenant_id = $2");
    let row = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(id)
        .bind(tenant_id)
        .fetch_optional(conn)
        .await?;
    row.as_ref().map(JobRow::from_row).transpose()
}

pub async fn job_by_id(db: &Db, tenant_id: &str, id: &str) -> Result<Option<JobRow>, StoreError> {
    job_in(&db.pool, tenant_id, id).await
}

/// A page of the tenant's jobs with their artifact rows, newest first, strictly after the cursor
/// `(created_at, id)`: one query (the page joined with its artifacts) whatever the page size.
pub async fn list_jobs(
    db: &Db,
    tenant_id: &str,
    status: Option<api::JobStatus>,
    after: Option<(i64, String)>,
    limit: i64,
) -> Result<Vec<(JobRow, Vec<ArtifactRow>)>, StoreError> {
    let (cursor_ms, cursor_id) = after.unwrap_or((i64::MAX, String::new()));
    let has_cursor = cursor_ms != i64::MAX;
    let sql = format!(
        "SELECT j.*, a.name AS artifact_name, a.attempt AS artifact_attempt, a.media_type AS artifact_media_type, \
         a.size_bytes AS artifact_size_bytes, a.sha256 AS artifact_sha256, a.storage_key AS artifact_storage_key \
         FROM (SELECT {JOB_COLUMNS} FROM jobs WHERE tenant_id = $1 AND ($2 = '' OR status = $2) \
         AND ($3 = 0 OR created_at < $4 OR (created_at = $4 AND id < $5)) ORDER BY created_at DESC, id DESC LIMIT $6) j \
         LEFT JOIN artifacts a ON a.job_id = j.id ORDER BY j.created_at DESC, j.id DESC, a.name"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(sql))
        .bind(tenant_id)
        .bind(status.map_or("", api::JobStatus::name))
        .bind(has_cursor as i64)
        .bind(cursor_ms)
        .bind(cursor_id)
        .bind(limit)
        .fetch_all(&db.pool)
        .await?;
    let mut page: Vec<(JobRow, Vec<ArtifactRow>)> = Vec::new();
    for row in &rows {
        let id: String = row.try_get("id")?;
        if page.last().is_none_or(|(job, _)| job.id.to_string() != id) {
            page.push((JobRow::from_row(row)?, Vec::new()));
        }
        let name: Option<String> = row.try_get("artifact_name")?;
        if let (Some(name), Some((_, artifacts))) = (name, page.last_mut()) {
            artifacts.push(ArtifactRow {
                name,
                attempt: row.try_get("artifact_attempt")?,
                media_type: row.try_get("artifact_media_type")?,
                size_bytes: row.try_get("artifact_size_bytes")?,
                sha256: row.try_get("artifact_sha256")?,
                storage_key: row.try_get("artifact_storage_key")?,
            });
        }
    }
    Ok(page)
}

/// The job's published artifact rows, read through `conn`, by name.
pub async fn artifacts_in<'e>(
    conn: impl Executor<'e, Database = Any>,
    job_id: &str,
) -> Result<Vec<ArtifactRow>, StoreError> {
    Ok(sqlx::query_as("SELECT name, attempt, media_type, size_bytes, sha256, storage_key FROM artifacts WHERE job_id = $1 ORDER BY name")
        .bind(job_id)
        .fetch_all(conn)
        .await?)
}

pub async fn artifacts_of(db: &Db, job_id: &str) -> Result<Vec<ArtifactRow>, StoreError> {
    artifacts_in(&db.pool, job_id).await
}

/// The events of a job after `after_seq`, oldest first.
pub async fn events_after(
    db: &Db,
    job_id: &str,
    after_seq: i64,
    limit: i64,
) -> Result<Vec<EventRow>, StoreError> {
    Ok(sqlx::query_as("SELECT seq, attempt, kind, data FROM job_events WHERE job_id = $1 AND seq > $2 ORDER BY seq LIMIT $3")
        .bind(job_id)
        .bind(after_seq)
        .bind(limit)
        .fetch_all(&db.pool)
        .await?)
}

/// How many of the tenant's jobs are queued or running (for the per-tenant limit).
pub async fn active_job_count<'e>(
    conn: impl Executor<'e, Database = Any>,
    tenant_id: &str,
) -> Result<i64, StoreError> {
    let row = sqlx::query(
        "SELECT COUNT(*) AS n FROM jobs WHERE tenant_id = $1 AND status IN ('queued', 'running')",
    )
    .bind(tenant_id)
    .fetch_one(conn)
    .await?;
    Ok(row.try_get("n")?)
}

/// Jobs per status over all tenants (for `/metrics`).
pub async fn job_counts(db: &Db) -> Result<Vec<(api::JobStatus, i64)>, StoreError> {
    let rows =
        sqlx::query("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status ORDER BY status")
            .fetch_all(&db.pool)
            .await?;
    rows.iter()
        .map(|r| Ok((r.try_get::<StoredStatus, _>("status")?.0, r.try_get("n")?)))
        .collect()
}

/// Removes a terminal or queued job with its events and artifact rows; answers the storage keys
/// to delete (mesh and artifacts), or `None` when the job is running (it must be cancelled first).
pub async fn delete_job(
    db: &Db,
    tenant_id: &str,
    id: &str,
) -> Result<Option<Vec<String>>, StoreError> {
    let mut tx = begin_write(db).await?;
    let Some(job) = job_in(&mut *tx, tenant_id, id).await? else {
        return Ok(Some(Vec::new()));
    };
    if job.status == api::JobStatus::Running {
        return Ok(None);
    }
    let mut keys = vec![job.mesh_key];
    keys.extend(
        artifacts_in(&mut *tx, id)
            .await?
            .into_iter()
            .map(|a| a.storage_key),
    );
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
