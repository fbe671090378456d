//! The job resource: submission (`POST /v1/jobs`), status, listing, cancellation and deletion.

use axum::extract::multipart::MultipartRejection;
use axum::extract::{Multipart, Path, Query, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine;
use sha2::{Digest, Sha256};

use super::multipart::{Submission, read_submission};
use super::responses::{
    BadRequest, Conflict, NotFound, PayloadTooLarge, TooManyRequests, Unauthorized, Unprocessable,
    UnsupportedMediaType,
};
use super::{AppState, Auth, job_location};
use crate::error::ApiError;
use crate::hub::Wake;
use crate::queue::{self, CancelResult};
use crate::storage;
use crate::store::{
    self, IdempotencyKey, InputKind, JobRow, KeyBinding, NewJob, Submitted, Tenant,
};
use crate::views::job_view;

/// The job endpoints.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs", post(create_job).get(list_jobs))
        .route("/v1/jobs/{id}", get(get_job).delete(delete_job))
        .route("/v1/jobs/{id}/cancel", post(cancel_job))
}

/// The OpenAPI paths of this module.
#[derive(utoipa::OpenApi)]
#[openapi(paths(create_job, get_job, list_jobs, cancel_job, delete_job))]
pub struct Doc;

/// The tenant's job with `id` (a malformed id is simply not found).
pub async fn load_job(state: &AppState, tenant: &Tenant, id: &str) -> Result<JobRow, ApiError> {
    if uuid::Uuid::parse_str(id).is_err() {
        return Err(ApiError::not_found("job"));
    }
    store::job_by_id(&state.db, &tenant.id, id)
        .await?
        .ok_or_else(|| ApiError::not_found("job"))
}

/// The job body with its artifacts, and `Retry-After` while it is not terminal.
pub async fn job_response(
    state: &AppState,
    row: &JobRow,
    status: StatusCode,
) -> Result<Response, ApiError> {
    let artifacts = store::artifacts_of(&state.db, &row.id.to_string()).await?;
    let view = job_view(row, &artifacts);
    let mut r = (status, Json(&view)).into_response();
    if !view.status.is_terminal() {
        r.headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from_static("2"));
    }
    Ok(r)
}

/// Submit a design job.
///
/// Multipart parts: `mesh` (the surface file: OBJ, STL, PLY, glTF/GLB) or `tube` (a stent as
/// JSON: centreline and radii, from which the service builds the tube), optional `params`
/// (JSON `DesignParams`) and optional `webhook_url`. The input and parameters are checked
/// before the job is queued: a tube description that fails a check (a kinked centreline, a
/// radius that is not positive, ...) is a 422 with the check's code.
#[utoipa::path(
    post, path = "/v1/jobs", tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header, description = "Same key and body answer the same job (also when the requests overlap); same key with another body: 422. A request that did not finish (the client hung up, the server stopped) leaves the key free.")),
    request_body(content = super::multipart::JobSubmission, content_type = "multipart/form-data", description = "`mesh` file part or `tube` JSON part (`application/json`), optional `params` JSON part, optional `webhook_url` text part."),
    responses(
        (status = 202, description = "Queued (or the existing job for a repeated idempotency key)", body = api::Job,
            headers(("Location" = String, description = "The job's URL"))),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 413, response = PayloadTooLarge),
        (status = 415, response = UnsupportedMediaType),
        (status = 422, response = Unprocessable),
        (status = 429, response = TooManyRequests),
    )
)]
async fn create_job(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    let result = submission_response(&state, &tenant, &headers, multipart).await;
    if result.is_err() {
        crate::metrics::count(crate::metrics::JOBS_REJECTED);
    }
    result
}

/// A submission checked and ready to be queued.
struct CheckedSubmission {
    submission: Submission,
    params: solver::params::DesignParams,
    /// The wire parameters as stored (and answered) with the job.
    params_json: String,
    mesh_sha256: String,
}

/// The answer to a submission: the queued job, the replayed one for a repeated idempotency key,
/// or the problem.
async fn submission_response(
    state: &AppState,
    tenant: &Tenant,
    headers: &HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    let idempotency_key = idempotency_key_of(headers)?;
    let checked =
        checked_submission(state, read_submission(multipart, &state.limits).await?).await?;
    let request_sha256 = request_sha256_of(&checked);
    let key = idempotency_key.as_deref().map(|key| IdempotencyKey {
        key,
        request_sha256: &request_sha256,
    });
    // A repeated request is answered at once: its input passed the check the first time.
    if let Some(key) = key
        && let Some(binding) = store::key_binding(&state.db.pool, &tenant.id, key).await?
    {
        return bound_key_response(state, tenant, binding).await;
    }
    queued_job_response(state, tenant, checked, key).await
}

/// The answer for an idempotency key that is already bound: the job it names, or 422 when it
/// was used with another request.
async fn bound_key_response(
    state: &AppState,
    tenant: &Tenant,
    binding: KeyBinding,
) -> Result<Response, ApiError> {
    match binding {
        KeyBinding::Job(job_id) => replayed_job_response(state, tenant, &job_id).await,
        KeyBinding::OtherRequest => Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "idempotency_key_reused",
            "Idempotency-Key",
            "this Idempotency-Key was used with a different request body",
        )),
    }
}

/// The `Idempotency-Key` header: an empty key is the same as no key; any other value of up to
/// 255 bytes is a key (bytes outside visible ASCII are kept, as the lossy UTF-8 of the value).
fn idempotency_key_of(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    match headers.get("idempotency-key") {
        None => Ok(None),
        Some(v) if v.as_bytes().iter().all(u8::is_ascii_whitespace) => Ok(None),
        Some(v) => {
            let key = String::from_utf8_lossy(v.as_bytes()).into_owned();
            if key.len() > 255 {
                return Err(ApiError::field(
                    StatusCode::BAD_REQUEST,
                    "invalid_idempotency_key",
                    "Idempotency-Key",
                    "the Idempotency-Key must be at most 255 bytes",
                ));
            }
            Ok(Some(key))
        }
    }
}

/// The submission with its parameters parsed and converted, its limits and webhook URL checked
/// (form, length, and a host on a network the policy allows).
async fn checked_submission(
    state: &AppState,
    submission: Submission,
) -> Result<CheckedSubmission, ApiError> {
    let (wire, params) = checked_params(&submission, &state.limits)?;
    if let Some(url) = &submission.webhook_url {
        crate::webhook_url::resolved_checked_url(url, state.webhook_policy)
            .await
            .map_err(|e| {
                ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    e.code(),
                    "webhook_url",
                    e.to_string(),
                )
            })?;
    }
    let params_json = serde_json::to_string(&wire).map_err(|e| ApiError::Internal(e.into()))?;
    let mesh_sha256 = hex::encode(Sha256::digest(&submission.mesh));
    Ok(CheckedSubmission {
        submission,
        params,
        params_json,
        mesh_sha256,
    })
}

/// The wire and solver parameters of a submission, within the server's limits. The analysis
/// endpoint checks its parameters with this too.
pub(super) fn checked_params(
    submission: &Submission,
    limits: &super::Limits,
) -> Result<(api::DesignParams, solver::params::DesignParams), ApiError> {
    let wire = match &submission.params_json {
        Some(json) => crate::params::parse_wire_params(json).map_err(invalid_params)?,
        None => api::DesignParams::default(),
    };
    if let Some(n) = wire.triangles_target
        && n > limits.triangles_max
    {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "resolution_too_high",
            "triangles_target",
            format!(
                "triangles_target is {n}; this server accepts at most {}",
                limits.triangles_max
            ),
        ));
    }
    let params = crate::params::solver_params(&wire, limits.faces_max).map_err(invalid_params)?;
    Ok((wire, params))
}

fn invalid_params(e: crate::params::ParamError) -> ApiError {
    ApiError::field(
        StatusCode::UNPROCESSABLE_ENTITY,
        "invalid_parameters",
        e.field.clone(),
        e.to_string(),
    )
}

/// The hash an idempotency key is bound to: every part of the request that shapes the job, each
/// prefixed by its length so that no two different requests concatenate alike.
fn request_sha256_of(checked: &CheckedSubmission) -> String {
    let mut h = Sha256::new();
    for part in [
        checked.submission.kind.name().as_bytes(),
        checked.mesh_sha256.as_bytes(),
        checked.params_json.as_bytes(),
        checked
            .submission
            .webhook_url
            .as_deref()
            .unwrap_or("")
            .as_bytes(),
        checked
            .submission
            .file_name
            .as_deref()
            .unwrap_or("")
            .as_bytes(),
    ] {
        h.update((part.len() as u64).to_le_bytes());
        h.update(part);
    }
    hex::encode(h.finalize())
}

/// The job an earlier request with the same idempotency key created, marked as replayed.
async fn replayed_job_response(
    state: &AppState,
    tenant: &Tenant,
    job_id: &str,
) -> Result<Response, ApiError> {
    let row = store::job_by_id(&state.db, &tenant.id, job_id)
        .await?
        .ok_or_else(|| ApiError::not_found("job"))?;
    let artifacts = store::artifacts_of(&state.db, job_id).await?;
    let mut r = (StatusCode::ACCEPTED, Json(job_view(&row, &artifacts))).into_response();
    r.headers_mut()
        .insert(header::LOCATION, job_location(job_id));
    r.headers_mut()
        .insert("idempotent-replayed", HeaderValue::from_static("true"));
    Ok(r)
}

/// 202 with the newly queued job, after the tenant's limit and the solver's input check. The
/// job and its idempotency key are written together, in one transaction after the check.
async fn queued_job_response(
    state: &AppState,
    tenant: &Tenant,
    checked: CheckedSubmission,
    idempotency_key: Option<IdempotencyKey<'_>>,
) -> Result<Response, ApiError> {
    let active_max = tenant
        .running_max
        .unwrap_or(state.limits.tenant_active_jobs_max);
    // Refuse early, before the costly check, when the tenant is full already; the insert counts
    // again under the tenant's lock, which is what makes the limit hold.
    let active = store::active_job_count(&state.db.pool, &tenant.id).await?;
    if active >= active_max {
        return Err(too_many_active_jobs(active, active_max));
    }
    let summary = input_summary(state, &checked).await?;
    let job_id = uuid::Uuid::now_v7().to_string();
    let CheckedSubmission {
        submission,
        params_json,
        mesh_sha256,
        ..
    } = checked;
    let mesh_key = storage::mesh_key(&tenant.id, &job_id);
    state
        .storage
        .put(&mesh_key, submission.mesh.clone())
        .await?;
    let new = NewJob {
        id: job_id.clone(),
        tenant_id: tenant.id.clone(),
        params: params_json,
        input_kind: submission.kind,
        mesh_key: mesh_key.clone(),
        mesh_file_name: submission.file_name,
        mesh_size: submission.mesh.len() as i64,
        mesh_sha256,
        mesh_vertices: summary.n_vertices as i64,
        mesh_faces: summary.n_faces as i64,
        webhook_url: submission.webhook_url,
        attempts_max: state.limits.attempts_max,
    };
    let submitted = store::submit_job(&state.db, &new, idempotency_key, active_max).await;
    if !matches!(submitted, Ok(Submitted::Queued(_))) {
        // No job names the stored mesh.
        if let Err(e) = state.storage.delete(&mesh_key).await {
            tracing::warn!(error = format!("{e:#}"), key = %mesh_key, "deleting an unused mesh failed");
        }
    }
    let row = match submitted? {
        Submitted::Queued(row) => *row,
        Submitted::Bound(binding) => return bound_key_response(state, tenant, binding).await,
        Submitted::TenantFull { active } => return Err(too_many_active_jobs(active, active_max)),
    };
    crate::metrics::count(crate::metrics::JOBS_SUBMITTED);
    state.hub.wake(Wake::Queued);
    state.hub.wake(Wake::Job(job_id.clone()));
    tracing::info!(job_id = %job_id, tenant = %tenant.name, "job queued");
    let mut r = (StatusCode::ACCEPTED, Json(job_view(&row, &[]))).into_response();
    r.headers_mut()
        .insert(header::LOCATION, job_location(&job_id));
    Ok(r)
}

/// 429: the tenant has `active` queued or running jobs, its limit `active_max`.
fn too_many_active_jobs(active: i64, active_max: i64) -> ApiError {
    ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too_many_active_jobs",
        format!("the tenant has {active} queued or running jobs; the limit is {active_max}"),
    )
    .with_retry_after(5)
}

/// The solver's summary of the mesh (on a blocking thread), or the 422 that says why it cannot
/// become a job.
async fn input_summary(
    state: &AppState,
    checked: &CheckedSubmission,
) -> Result<solver::pipeline::InputSummary, ApiError> {
    tracing::info!(
        mesh_bytes = checked.submission.mesh.len(),
        "checking the submitted mesh"
    );
    if state.test_check_delay_ms > 0 {
        tokio::time::sleep(std::time::Duration::from_millis(state.test_check_delay_ms)).await;
    }
    let mesh = checked.submission.mesh.clone();
    let file_name = checked.submission.file_name.clone();
    let kind = checked.submission.kind;
    let params = checked.params.clone();
    tokio::task::spawn_blocking(move || {
        solver::pipeline::check_source(kind.source(&mesh, file_name.as_deref()), &params)
    })
    .await
    .map_err(|e| ApiError::task("the input check", e))?
    .map_err(|e| rejected_input(e, kind))
}

/// The solver's rejection of an input as a 422 naming the parameter, or else the input part.
pub(super) fn rejected_input(e: solver::pipeline::DesignError, kind: InputKind) -> ApiError {
    let field = match &e {
        solver::pipeline::DesignError::Params(p) => Some(p.field.to_string()),
        _ => Some(kind.name().to_string()),
    };
    ApiError::Client {
        status: StatusCode::UNPROCESSABLE_ENTITY,
        code: e.code(),
        detail: e.to_string(),
        field,
        retry_after_s: None,
    }
}

/// A job's status, progress, artifacts and error.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job; `Retry-After` while not terminal", body = api::Job),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
    )
)]
async fn get_job(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let row = load_job(&state, &tenant, &id).await?;
    job_response(&state, &row, StatusCode::OK).await
}

#[derive(serde::Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
struct ListQuery {
    /// Only jobs in this state: queued, running, succeeded, failed, cancelled.
    status: Option<String>,
    /// 1 to 100, default 20.
    #[param(value_type = Option<i64>, minimum = 1, maximum = 100)]
    page_size: Option<String>,
    /// `next_page_token` of the previous page.
    page_token: Option<String>,
    /// Only the job submitted with this `Idempotency-Key`: a page of that one job, or none.
    idempotency_key: Option<String>,
}

/// A validated list query.
struct ListRequest {
    status: Option<api::JobStatus>,
    page_size: i64,
    cursor: Option<(i64, String)>,
    idempotency_key: Option<String>,
}

fn page_token_of(row: &JobRow) -> String {
    base64::engine::general_purpose::URL_SAFE_NO_PAD
        .encode(format!("{}:{}", row.created_at, row.id))
}

fn cursor_of(token: &str) -> Option<(i64, String)> {
    let text = String::from_utf8(
        base64::engine::general_purpose::URL_SAFE_NO_PAD
            .decode(token)
            .ok()?,
    )
    .ok()?;
    let (ms, id) = text.split_once(':')?;
    uuid::Uuid::parse_str(id).ok()?;
    Some((ms.parse().ok()?, id.to_string()))
}

fn list_request_of(query: ListQuery) -> Result<ListRequest, ApiError> {
    let invalid = |field: &str, detail: &str| {
        ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_query",
            field,
            detail,
        )
    };
    let status = match query.status.as_deref() {
        None => None,
        Some(s) => Some(api::JobStatus::from_name(s).ok_or_else(|| {
            invalid(
                "status",
                "status must be one of queued, running, succeeded, failed, cancelled",
            )
        })?),
    };
    let page_size = match query.page_size.as_deref().filter(|s| !s.is_empty()) {
        None => 20,
        Some(s) => s
            .parse::<i64>()
            .ok()
            .filter(|n| (1..=100).contains(n))
            .ok_or_else(|| invalid("page_size", "page_size must be an integer from 1 to 100"))?,
    };
    let cursor = match query.page_token.as_deref() {
        None => None,
        Some(t) => Some(cursor_of(t).ok_or_else(|| {
            invalid("page_token", "page_token is not a token this server issued")
        })?),
    };
    Ok(ListRequest {
        status,
        page_size,
        cursor,
        idempotency_key: query.idempotency_key,
    })
}

/// The tenant's jobs, newest first, with cursor pagination.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "One page of jobs", body = api::JobPage),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 422, response = Unprocessable),
    )
)]
async fn list_jobs(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    query: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) = query
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))?;
    let request = list_request_of(query)?;
    let mut rows = match &request.idempotency_key {
        Some(key) => job_by_idempotency_key(&state, &tenant, key, request.status).await?,
        None => {
            store::list_jobs(
                &state.db,
                &tenant.id,
                request.status,
                request.cursor,
                request.page_size + 1,
            )
            .await?
        }
    };
    let next_page_token = if rows.len() as i64 > request.page_size {
        rows.truncate(request.page_size as usize);
        rows.last().map(|(row, _)| page_token_of(row))
    } else {
        None
    };
    Ok(Json(api::JobPage {
        jobs: rows
            .iter()
            .map(|(row, artifacts)| job_view(row, artifacts))
            .collect(),
        next_page_token,
    })
    .into_response())
}

/// The tenant's job bound to `key` with its artifacts, if it has `status` (when given): none or
/// one row.
async fn job_by_idempotency_key(
    state: &AppState,
    tenant: &Tenant,
    key: &str,
    status: Option<api::JobStatus>,
) -> Result<Vec<(JobRow, Vec<store::ArtifactRow>)>, ApiError> {
    let Some(id) = store::job_id_by_idempotency_key(&state.db, &tenant.id, key).await? else {
        return Ok(Vec::new());
    };
    let Some(row) = store::job_by_id(&state.db, &tenant.id, &id)
        .await?
        .filter(|row| status.is_none_or(|s| row.status == s))
    else {
        return Ok(Vec::new());
    };
    let artifacts = store::artifacts_of(&state.db, &id).await?;
    Ok(vec![(row, artifacts)])
}

/// Cancel a job: a queued job is cancelled at once, a running one stops within about a second
/// (its worker reads the flag every `--cancel-poll-ms`) and ends `cancelled`.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Already cancelled", body = api::Job),
        (status = 202, description = "Cancelled, or cancellation requested", body = api::Job),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
        (status = 409, response = Conflict),
    )
)]
async fn cancel_job(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    load_job(&state, &tenant, &id).await?;
    let result = queue::cancel_job(&state.db, &tenant.id, &id).await?;
    state.hub.wake(Wake::Job(id.clone()));
    let row = load_job(&state, &tenant, &id).await?;
    match result {
        CancelResult::NotFound => Err(ApiError::not_found("job")),
        CancelResult::Cancelled | CancelResult::Requested => {
            job_response(&state, &row, StatusCode::ACCEPTED).await
        }
        CancelResult::AlreadyTerminal if row.status == api::JobStatus::Cancelled => {
            job_response(&state, &row, StatusCode::OK).await
        }
        CancelResult::AlreadyTerminal => Err(ApiError::new(
            StatusCode::CONFLICT,
            "job_finished",
            format!("the job already {}", row.status.name()),
        )),
    }
}

/// Delete a job with its input, events and artifacts. A running job must be cancelled first.
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
        (status = 409, response = Conflict),
    )
)]
async fn delete_job(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    load_job(&state, &tenant, &id).await?;
    let Some(keys) = store::delete_job(&state.db, &tenant.id, &id).await? else {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "job_running",
            "the job is running; cancel it first",
        ));
    };
    for key in keys {
        if let Err(e) = state.storage.delete(&key).await {
            tracing::warn!(error = format!("{e:#}"), key = %key, "deleting a stored object failed");
        }
    }
    state.hub.wake(Wake::Job(id));
    Ok(StatusCode::NO_CONTENT.into_response())
}
