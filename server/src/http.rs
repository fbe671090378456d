//! The HTTP API: `/v1` job endpoints, server-sent events, artifacts, OpenAPI, health and metrics.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::multipart::MultipartRejection;
use axum::extract::{DefaultBodyLimit, FromRequestParts, Multipart, Path, Query, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use base64::Engine;
use bytes::Bytes;
use futures::Stream;
use sha2::{Digest, Sha256};
use utoipa::OpenApi;

use crate::db::Db;
use crate::error::{ApiError, code_of_status, problem, problem_response};
use crate::hub::{Hub, Wake};
use crate::metrics::Metrics;
use crate::queue::{self, CancelResult};
use crate::storage::{self, Storage};
use crate::store::{self, IdempotencyClaim, NewJob, Tenant};
use crate::views::job_view;

/// Limits of the API, each answering problem+json when exceeded.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Whole request body (413).
    pub body_bytes_max: usize,
    /// Mesh part (413).
    pub mesh_bytes_max: usize,
    /// Mesh faces, passed to the solver's check (422).
    pub faces_max: usize,
    /// Largest `triangles_target` (422).
    pub triangles_max: u64,
    /// Queued plus running jobs per tenant (429).
    pub tenant_active_jobs_max: i64,
    /// Attempts per job before it fails.
    pub attempts_max: i64,
    /// How often an SSE stream re-reads the table without a wake-up (SQLite across processes).
    pub sse_poll_ms: u64,
}

/// Shared state of every handler.
#[derive(Clone)]
pub struct AppState {
    pub db: Db,
    pub storage: Storage,
    pub hub: Hub,
    pub metrics: Arc<Metrics>,
    pub limits: Limits,
    /// Becomes true when the process shuts down; open event streams end then.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
}

#[derive(OpenApi)]
#[openapi(
    info(title = "auxetic design service", description = "Design programmable auxetic surfaces: submit a mesh, follow progress, download the cut pattern."),
    paths(create_job, get_job, list_jobs, job_events, get_artifact, cancel_job, delete_job, livez, readyz, metrics),
    components(schemas(api::Job, api::JobPage, api::Problem, api::DesignParams, api::Progress, api::StatusEvent, api::Health)),
    modifiers(&BearerAuth),
    security(("bearer" = []))
)]
pub struct ApiDoc;

struct BearerAuth;

impl utoipa::Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// The router with every route, limit and error conversion.
pub fn router(state: AppState) -> Router {
    let body_limit = state.limits.body_bytes_max;
    let counters = state.metrics.clone();
    Router::new()
        .route("/v1/jobs", post(create_job).get(list_jobs))
        .route("/v1/jobs/{id}", get(get_job).delete(delete_job))
        .route("/v1/jobs/{id}/events", get(job_events))
        .route("/v1/jobs/{id}/artifacts/{name}", get(get_artifact))
        .route("/v1/jobs/{id}/cancel", post(cancel_job))
        .route("/openapi.json", get(openapi_json))
        .route("/livez", get(livez))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .fallback(fallback)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(body_limit.saturating_add(64 * 1024)))
        .layer(axum::middleware::map_response(move |r: Response| {
            let counters = counters.clone();
            async move {
                let r = problem_for_plain_errors(r);
                counters.count_status(r.status().as_u16());
                r
            }
        }))
        .layer(
            tower_http::trace::TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<_>| {
                let request_id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("").to_string();
                tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %request_id)
            }),
        )
        .layer(tower_http::request_id::PropagateRequestIdLayer::x_request_id())
        .layer(tower_http::request_id::SetRequestIdLayer::x_request_id(tower_http::request_id::MakeRequestUuid))
        .with_state(state)
}

/// Turns any 4xx/5xx that is not already problem+json (axum's rejections, tower-http's limits)
/// into a problem document with a stable code, keeping the other headers (for example `Allow`).
fn problem_for_plain_errors(response: Response) -> Response {
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    let is_problem = response
        .headers()
        .get(header::CONTENT_TYPE)
        .is_some_and(|v| v.as_bytes().starts_with(api::PROBLEM_MEDIA_TYPE.as_bytes()));
    if is_problem {
        return response;
    }
    let (parts, _body) = response.into_parts();
    let mut converted = problem_response(&problem(
        status,
        code_of_status(status),
        status.canonical_reason().map(str::to_string),
        None,
    ));
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            converted.headers_mut().insert(name.clone(), value.clone());
        }
    }
    converted
}

async fn fallback() -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "not_found",
        "no such endpoint; see /openapi.json",
    )
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "this endpoint does not accept that method; see /openapi.json",
    )
}

/// The authenticated tenant of a request.
pub struct Auth(pub Tenant);

impl FromRequestParts<AppState> for Auth {
    type Rejection = Response;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let unauthorized = |detail: &str| {
            let mut r =
                ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", detail).into_response();
            r.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            r
        };
        let Some(value) = parts.headers.get(header::AUTHORIZATION) else {
            return Err(unauthorized(
                "send the API key as `Authorization: Bearer <key>`",
            ));
        };
        let key = value
            .to_str()
            .ok()
            .and_then(|v| {
                v.strip_prefix("Bearer ")
                    .or_else(|| v.strip_prefix("bearer "))
            })
            .map(str::trim);
        let Some(key) = key.filter(|k| !k.is_empty()) else {
            return Err(unauthorized(
                "the Authorization header must be `Bearer <key>`",
            ));
        };
        match store::tenant_by_key(&state.db, key).await {
            Ok(Some(tenant)) => Ok(Auth(tenant)),
            Ok(None) => Err(unauthorized("unknown API key")),
            Err(e) => Err(ApiError::Internal(e).into_response()),
        }
    }
}

fn job_location(id: &str) -> HeaderValue {
    HeaderValue::from_str(&format!("/v1/jobs/{id}"))
        .unwrap_or_else(|_| HeaderValue::from_static("/v1/jobs"))
}

/// The multipart form of a submission, for the OpenAPI document.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
struct JobSubmission {
    /// The surface: OBJ, STL (ascii or binary), PLY or glTF/GLB.
    #[schema(value_type = String, format = Binary)]
    mesh: Vec<u8>,
    /// Design parameters as JSON; every field optional.
    params: Option<api::DesignParams>,
    /// http(s) URL that receives the signed terminal-state webhook.
    webhook_url: Option<String>,
}

/// One submission read from the multipart body.
struct Submission {
    mesh: Bytes,
    file_name: Option<String>,
    params_json: Option<Bytes>,
    webhook_url: Option<String>,
}

async fn read_submission(
    multipart: Result<Multipart, MultipartRejection>,
    limits: &Limits,
) -> Result<Submission, ApiError> {
    let mut multipart = multipart.map_err(|e| {
        ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "multipart_expected",
            format!("send multipart/form-data with a `mesh` file part: {e}"),
        )
    })?;
    let mut submission = Submission {
        mesh: Bytes::new(),
        file_name: None,
        params_json: None,
        webhook_url: None,
    };
    let mut has_mesh = false;
    loop {
        let field = match multipart.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => return Err(multipart_error(e)),
        };
        let name = field.name().unwrap_or("").to_string();
        match name.as_str() {
            "mesh" => {
                submission.file_name = field.file_name().map(str::to_string);
                let bytes = field.bytes().await.map_err(multipart_error)?;
                if bytes.len() > limits.mesh_bytes_max {
                    return Err(ApiError::field(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "mesh_too_large",
                        "mesh",
                        format!(
                            "the mesh has {} bytes; the limit is {}",
                            bytes.len(),
                            limits.mesh_bytes_max
                        ),
                    ));
                }
                submission.mesh = bytes;
                has_mesh = true;
            }
            "params" => {
                let bytes = field.bytes().await.map_err(multipart_error)?;
                // JSON `null` (and an empty part) mean "no parameters", as the schema's
                // nullable `params` says.
                let text = String::from_utf8_lossy(&bytes);
                let text = text.trim();
                if !(text.is_empty() || text == "null") {
                    submission.params_json = Some(bytes);
                }
            }
            "webhook_url" => {
                submission.webhook_url = Some(field.text().await.map_err(multipart_error)?)
            }
            other => {
                return Err(ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "unknown_part",
                    other,
                    format!(
                        "unknown multipart part {other:?}; the parts are `mesh` (file), `params` (JSON) and `webhook_url`"
                    ),
                ));
            }
        }
    }
    if !has_mesh {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "missing_mesh",
            "mesh",
            "the `mesh` file part is missing",
        ));
    }
    if submission.mesh.is_empty() {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "empty_mesh",
            "mesh",
            "the `mesh` file part is empty",
        ));
    }
    Ok(submission)
}

fn multipart_error(e: axum::extract::multipart::MultipartError) -> ApiError {
    let status = e.status();
    if status == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::new(
            status,
            "payload_too_large",
            format!("the request body is too large: {}", e.body_text()),
        )
    } else {
        ApiError::new(
            StatusCode::BAD_REQUEST,
            "invalid_multipart",
            format!("the multipart body is malformed: {}", e.body_text()),
        )
    }
}

fn invalid_params(e: crate::params::ParamError) -> ApiError {
    ApiError::field(
        StatusCode::UNPROCESSABLE_ENTITY,
        "invalid_parameters",
        e.field.clone(),
        e.to_string(),
    )
}

/// Submit a design job.
///
/// Multipart parts: `mesh` (the surface file: OBJ, STL, PLY, glTF/GLB), optional `params`
/// (JSON `DesignParams`) and optional `webhook_url`. The mesh and parameters are checked before
/// the job is queued.
#[utoipa::path(
    post, path = "/v1/jobs", tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header, description = "Same key and body answer the same job; same key with another body: 422; while the first is in flight: 409.")),
    request_body(content = JobSubmission, content_type = "multipart/form-data", description = "`mesh` file part, optional `params` JSON part, optional `webhook_url` text part."),
    responses(
        (status = 202, description = "Queued (or the existing job for a repeated idempotency key)", body = api::Job,
            headers(("Location" = String, description = "The job's URL"))),
        (status = 400, description = "Malformed request", body = api::Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 409, description = "The first request with this idempotency key is still in flight", body = api::Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body or mesh too large", body = api::Problem, content_type = "application/problem+json"),
        (status = 415, description = "Not multipart", body = api::Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid mesh or parameters", body = api::Problem, content_type = "application/problem+json"),
        (status = 429, description = "Too many active jobs for the tenant", body = api::Problem, content_type = "application/problem+json"),
    )
)]
async fn create_job(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    headers: HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    let result = create_job_inner(&state, &tenant, &headers, multipart).await;
    if result.is_err() {
        state
            .metrics
            .jobs_rejected
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    }
    result
}

async fn create_job_inner(
    state: &AppState,
    tenant: &Tenant,
    headers: &HeaderMap,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Response, ApiError> {
    let idempotency_key = match headers.get("idempotency-key") {
        // An empty key is the same as no key; any other header value of up to 255 bytes is a
        // key (bytes outside visible ASCII are kept, as the lossy UTF-8 of the value).
        Some(v) if v.as_bytes().iter().all(u8::is_ascii_whitespace) => None,
        Some(v) => {
            let key = Some(String::from_utf8_lossy(v.as_bytes()).into_owned())
                .filter(|k| k.len() <= 255)
                .ok_or_else(|| {
                    ApiError::field(
                        StatusCode::BAD_REQUEST,
                        "invalid_idempotency_key",
                        "Idempotency-Key",
                        "the Idempotency-Key must be at most 255 bytes",
                    )
                })?;
            Some(key.to_string())
        }
        None => None,
    };
    let submission = read_submission(multipart, &state.limits).await?;
    let wire = match &submission.params_json {
        Some(json) => crate::params::parse_wire_params(json).map_err(invalid_params)?,
        None => api::DesignParams::default(),
    };
    if let Some(n) = wire.triangles_target
        && n > state.limits.triangles_max
    {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "resolution_too_high",
            "triangles_target",
            format!(
                "triangles_target is {n}; this server accepts at most {}",
                state.limits.triangles_max
            ),
        ));
    }
    let params =
        crate::params::solver_params(&wire, state.limits.faces_max).map_err(invalid_params)?;
    if let Some(url) = &submission.webhook_url {
        let ok = url::Url::parse(url)
            .is_ok_and(|u| matches!(u.scheme(), "http" | "https") && u.host().is_some());
        if !ok {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_webhook_url",
                "webhook_url",
                "webhook_url must be an http or https URL",
            ));
        }
    }
    let params_json = serde_json::to_string(&wire).map_err(|e| ApiError::Internal(e.into()))?;
    let mesh_sha256 = hex::encode(Sha256::digest(&submission.mesh));

    if let Some(key) = &idempotency_key {
        let mut h = Sha256::new();
        for part in [
            mesh_sha256.as_bytes(),
            params_json.as_bytes(),
            submission.webhook_url.as_deref().unwrap_or("").as_bytes(),
            submission.file_name.as_deref().unwrap_or("").as_bytes(),
        ] {
            h.update((part.len() as u64).to_le_bytes());
            h.update(part);
        }
        let request_sha256 = hex::encode(h.finalize());
        match store::claim_idempotency_key(&state.db, &tenant.id, key, &request_sha256).await? {
            IdempotencyClaim::Reserved => {}
            IdempotencyClaim::Existing(job_id) => {
                let row = store::job_by_id(&state.db, &tenant.id, &job_id)
                    .await?
                    .ok_or_else(|| ApiError::not_found("job"))?;
                let artifacts = store::artifacts_of(&state.db, &job_id).await?;
                let mut r =
                    (StatusCode::ACCEPTED, Json(job_view(&row, &artifacts))).into_response();
                r.headers_mut()
                    .insert(header::LOCATION, job_location(&job_id));
                r.headers_mut()
                    .insert("idempotent-replayed", HeaderValue::from_static("true"));
                return Ok(r);
            }
            IdempotencyClaim::Mismatch => {
                return Err(ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "idempotency_key_reused",
                    "Idempotency-Key",
                    "this Idempotency-Key was used with a different request body",
                ));
            }
            IdempotencyClaim::InFlight => {
                return Err(ApiError::new(
                    StatusCode::CONFLICT,
                    "idempotency_key_in_flight",
                    "a request with this Idempotency-Key is still being processed; retry shortly",
                )
                .with_retry_after(1));
            }
        }
    }
    let result = accept_job(
        state,
        tenant,
        submission,
        params,
        params_json,
        mesh_sha256,
        idempotency_key.as_deref(),
    )
    .await;
    if result.is_err()
        && let Some(key) = &idempotency_key
    {
        store::release_idempotency_key(&state.db, &tenant.id, key).await?;
    }
    result
}

async fn accept_job(
    state: &AppState,
    tenant: &Tenant,
    submission: Submission,
    params: solver::params::DesignParams,
    params_json: String,
    mesh_sha256: String,
    idempotency_key: Option<&str>,
) -> Result<Response, ApiError> {
    let active_max = tenant
        .running_max
        .unwrap_or(state.limits.tenant_active_jobs_max);
    let active = store::active_job_count(&state.db, &tenant.id).await?;
    if active >= active_max {
        return Err(ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "too_many_active_jobs",
            format!("the tenant has {active} queued or running jobs; the limit is {active_max}"),
        )
        .with_retry_after(5));
    }
    let mesh = submission.mesh.clone();
    let file_name = submission.file_name.clone();
    let summary = tokio::task::spawn_blocking(move || {
        solver::pipeline::check_input(&mesh, file_name.as_deref(), &params)
    })
    .await
    .map_err(|e| ApiError::Internal(anyhow::anyhow!("input check panicked: {e}")))?
    .map_err(|e| {
        let field = match &e {
            solver::pipeline::DesignError::Params(p) => Some(p.field.to_string()),
            _ => Some("mesh".to_string()),
        };
        ApiError::Client {
            status: StatusCode::UNPROCESSABLE_ENTITY,
            code: e.code(),
            detail: e.to_string(),
            field,
            retry_after_s: None,
        }
    })?;
    let job_id = uuid::Uuid::now_v7().to_string();
    let mesh_key = storage::mesh_key(&tenant.id, &job_id);
    state
        .storage
        .put(&mesh_key, submission.mesh.clone())
        .await?;
    let new = NewJob {
        id: job_id.clone(),
        tenant_id: tenant.id.clone(),
        params: params_json,
        mesh_key,
        mesh_file_name: submission.file_name,
        mesh_size: submission.mesh.len() as i64,
        mesh_sha256,
        mesh_vertices: summary.n_vertices as i64,
        mesh_faces: summary.n_faces as i64,
        webhook_url: submission.webhook_url,
        attempts_max: state.limits.attempts_max,
    };
    let row = store::insert_job(&state.db, &new, idempotency_key).await?;
    state
        .metrics
        .jobs_submitted
        .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    state.hub.wake(Wake::Queued);
    state.hub.wake(Wake::Job(job_id.clone()));
    tracing::info!(job_id = %job_id, tenant = %tenant.name, "job queued");
    let mut r = (StatusCode::ACCEPTED, Json(job_view(&row, &[]))).into_response();
    r.headers_mut()
        .insert(header::LOCATION, job_location(&job_id));
    Ok(r)
}

/// The tenant's job with `id` (a malformed id is simply not found).
async fn load_job(state: &AppState, tenant: &Tenant, id: &str) -> Result<store::JobRow, ApiError> {
    if uuid::Uuid::parse_str(id).is_err() {
        return Err(ApiError::not_found("job"));
    }
    store::job_by_id(&state.db, &tenant.id, id)
        .await?
        .ok_or_else(|| ApiError::not_found("job"))
}

async fn job_response(
    state: &AppState,
    row: &store::JobRow,
    status: StatusCode,
) -> Result<Response, ApiError> {
    let artifacts = store::artifacts_of(&state.db, &row.id).await?;
    let view = job_view(row, &artifacts);
    let mut r = (status, Json(&view)).into_response();
    if !view.status.is_terminal() {
        r.headers_mut()
            .insert(header::RETRY_AFTER, HeaderValue::from_static("2"));
    }
    Ok(r)
}

/// A job's status, progress, artifacts and error.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job; `Retry-After` while not terminal", body = api::Job),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job for this tenant", body = api::Problem, content_type = "application/problem+json"),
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
}

fn page_token_of(row: &store::JobRow) -> String {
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

/// The tenant's jobs, newest first, with cursor pagination.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs",
    params(ListQuery),
    responses(
        (status = 200, description = "One page of jobs", body = api::JobPage),
        (status = 400, description = "Malformed query", body = api::Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid status, page size or token", body = api::Problem, content_type = "application/problem+json"),
    )
)]
async fn list_jobs(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    query: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(query) = query
        .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", e.body_text()))?;
    let status = match query.status.as_deref() {
        None => None,
        Some(s) => Some(api::JobStatus::from_name(s).ok_or_else(|| {
            ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_query",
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
            .ok_or_else(|| {
                ApiError::field(
                    StatusCode::UNPROCESSABLE_ENTITY,
                    "invalid_query",
                    "page_size",
                    "page_size must be an integer from 1 to 100",
                )
            })?,
    };
    let cursor = match query.page_token.as_deref() {
        None => None,
        Some(t) => Some(cursor_of(t).ok_or_else(|| {
            ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "invalid_query",
                "page_token",
                "page_token is not a token this server issued",
            )
        })?),
    };
    let mut rows = store::list_jobs(
        &state.db,
        &tenant.id,
        status.map(|s| s.name()),
        cursor,
        page_size + 1,
    )
    .await?;
    let next_page_token = if rows.len() as i64 > page_size {
        rows.truncate(page_size as usize);
        rows.last().map(page_token_of)
    } else {
        None
    };
    let mut jobs = Vec::with_capacity(rows.len());
    for row in &rows {
        let artifacts = store::artifacts_of(&state.db, &row.id).await?;
        jobs.push(job_view(row, &artifacts));
    }
    Ok(Json(api::JobPage {
        jobs,
        next_page_token,
    })
    .into_response())
}

/// Server-sent events of a job: `status`, `progress` and a final `done`.
///
/// Every `status` and `progress` event carries the job's sequence number as `id:`; reconnect
/// with `Last-Event-ID` to resume without loss or duplicates. `done` carries the terminal job
/// and closes the stream.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("Last-Event-ID" = Option<String>, Header, description = "Resume after this sequence number"),
    ),
    responses(
        (status = 200, description = "text/event-stream of status, progress and done events", content_type = "text/event-stream", body = String),
        (status = 400, description = "Malformed Last-Event-ID", body = api::Problem, content_type = "application/problem+json"),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job for this tenant", body = api::Problem, content_type = "application/problem+json"),
    )
)]
async fn job_events(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let row = load_job(&state, &tenant, &id).await?;
    let last_seq = match headers.get("last-event-id") {
        None => 0,
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
            .filter(|n| *n >= 0)
            .ok_or_else(|| {
                ApiError::field(
                    StatusCode::BAD_REQUEST,
                    "invalid_last_event_id",
                    "Last-Event-ID",
                    "Last-Event-ID must be a sequence number this stream sent",
                )
            })?,
    };
    let stream = event_stream(state, tenant, row.id, last_seq);
    Ok(Sse::new(stream)
        .keep_alive(
            KeepAlive::new()
                .interval(Duration::from_secs(15))
                .text("keep-alive"),
        )
        .into_response())
}

fn event_stream(
    state: AppState,
    tenant: Tenant,
    job_id: String,
    mut last_seq: i64,
) -> impl Stream<Item = Result<Event, Infallible>> {
    async_stream::stream! {
        let mut wakes = state.hub.subscribe();
        let mut shutdown = state.shutdown.clone();
        loop {
            if *shutdown.borrow() {
                break;
            }
            // Read the job before its events: if it was terminal then, every event is already in the table.
            let job = match store::job_by_id(&state.db, &tenant.id, &job_id).await {
                Ok(Some(job)) => job,
                Ok(None) => break,
                Err(e) => { tracing::warn!(error = format!("{e:#}"), "event stream read failed"); break; }
            };
            let events = match store::events_after(&state.db, &job_id, last_seq, 500).await {
                Ok(events) => events,
                Err(e) => { tracing::warn!(error = format!("{e:#}"), "event stream read failed"); break; }
            };
            let got_events = !events.is_empty();
            for e in events {
                last_seq = e.seq;
                yield Ok(Event::default().id(e.seq.to_string()).event(e.kind).data(e.data));
            }
            if got_events {
                continue;
            }
            if api::JobStatus::from_name(&job.status).is_some_and(|s| s.is_terminal()) {
                let artifacts = store::artifacts_of(&state.db, &job_id).await.unwrap_or_default();
                let body = serde_json::to_string(&job_view(&job, &artifacts)).unwrap_or_default();
                yield Ok(Event::default().event("done").data(body));
                break;
            }
            let timeout = tokio::time::sleep(Duration::from_millis(state.limits.sse_poll_ms));
            tokio::pin!(timeout);
            loop {
                tokio::select! {
                    _ = &mut timeout => break,
                    _ = shutdown.changed() => break,
                    wake = wakes.recv() => match wake {
                        Ok(Wake::Job(id)) if id == job_id => break,
                        Ok(_) => continue,
                        // Lagged: something was missed, so re-read.
                        Err(_) => break,
                    },
                }
            }
        }
    }
}

/// One artifact of a succeeded job, with its media type and an ETag (its sha256).
#[utoipa::path(
    get, path = "/v1/jobs/{id}/artifacts/{name}", tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("name" = String, Path, description = "Artifact file name, for example pattern.svg"),
        ("If-None-Match" = Option<String>, Header, description = "ETag of a copy the client has"),
    ),
    responses(
        (status = 200, description = "The file", content_type = "application/octet-stream", body = Vec<u8>,
            headers(("ETag" = String, description = "Quoted sha256 of the bytes"))),
        (status = 304, description = "The client's copy is current"),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job or artifact for this tenant", body = api::Problem, content_type = "application/problem+json"),
    )
)]
async fn get_artifact(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let row = load_job(&state, &tenant, &id).await?;
    let artifacts = store::artifacts_of(&state.db, &row.id).await?;
    let artifact = artifacts
        .into_iter()
        .find(|a| a.name == name)
        .ok_or_else(|| ApiError::not_found("artifact"))?;
    let etag = format!("\"{}\"", artifact.sha256);
    let matches = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| {
            v.split(',').any(|t| {
                let t = t.trim();
                t == "*" || t.trim_start_matches("W/") == etag
            })
        });
    let etag_value = HeaderValue::from_str(&etag).map_err(|e| ApiError::Internal(e.into()))?;
    if matches {
        let mut r = StatusCode::NOT_MODIFIED.into_response();
        r.headers_mut().insert(header::ETAG, etag_value);
        return Ok(r);
    }
    let bytes = state.storage.get(&artifact.storage_key).await?;
    let mut r = bytes.into_response();
    let media = HeaderValue::from_str(&artifact.media_type)
        .unwrap_or(HeaderValue::from_static("application/octet-stream"));
    r.headers_mut().insert(header::CONTENT_TYPE, media);
    r.headers_mut().insert(header::ETAG, etag_value);
    r.headers_mut().insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static("private, max-age=0, must-revalidate"),
    );
    if let Ok(v) = HeaderValue::from_str(&format!(
        "attachment; filename=\"{}\"",
        artifact.name.replace('"', "")
    )) {
        r.headers_mut().insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(r)
}

/// Cancel a job: a queued job is cancelled at once, a running one stops at its worker's next heartbeat.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 200, description = "Already cancelled", body = api::Job),
        (status = 202, description = "Cancelled, or cancellation requested", body = api::Job),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job for this tenant", body = api::Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job already succeeded or failed", body = api::Problem, content_type = "application/problem+json"),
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
        CancelResult::AlreadyTerminal if row.status == "cancelled" => {
            job_response(&state, &row, StatusCode::OK).await
        }
        CancelResult::AlreadyTerminal => Err(ApiError::new(
            StatusCode::CONFLICT,
            "job_finished",
            format!("the job already {}", row.status),
        )),
    }
}

/// Delete a job with its input, events and artifacts. A running job must be cancelled first.
#[utoipa::path(
    delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 401, description = "Missing or unknown API key", body = api::Problem, content_type = "application/problem+json"),
        (status = 404, description = "No such job for this tenant", body = api::Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job is running; cancel it first", body = api::Problem, content_type = "application/problem+json"),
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

async fn openapi_json() -> Response {
    let mut doc = ApiDoc::openapi();
    // Health, metrics and the document itself are open; every /v1 endpoint needs the key.
    for (path, item) in doc.paths.paths.iter_mut() {
        if !path.starts_with("/v1/") {
            for op in [&mut item.get, &mut item.post, &mut item.delete]
                .into_iter()
                .flatten()
            {
                op.security = Some(vec![
                    utoipa::openapi::security::SecurityRequirement::default(),
                ]);
            }
        }
    }
    let mut r = Json(doc).into_response();
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}

/// Liveness: the process serves HTTP.
#[utoipa::path(get, path = "/livez", tag = "health", responses((status = 200, description = "Alive", body = api::Health)))]
async fn livez() -> Json<api::Health> {
    Json(api::Health {
        status: "ok".into(),
    })
}

/// Readiness: the database and the object store answer.
#[utoipa::path(get, path = "/readyz", tag = "health", responses(
    (status = 200, description = "Ready", body = api::Health),
    (status = 503, description = "A dependency does not answer", body = api::Problem, content_type = "application/problem+json"),
))]
async fn readyz(State(state): State<AppState>) -> Result<Json<api::Health>, ApiError> {
    let unavailable = |what: &str, e: anyhow::Error| {
        tracing::warn!(error = format!("{e:#}"), "{what} not ready");
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "not_ready",
            format!("the {what} does not answer"),
        )
    };
    state
        .db
        .ping()
        .await
        .map_err(|e| unavailable("database", e))?;
    state
        .storage
        .ping()
        .await
        .map_err(|e| unavailable("object store", e))?;
    Ok(Json(api::Health {
        status: "ready".into(),
    }))
}

/// Prometheus metrics in the text exposition format.
#[utoipa::path(get, path = "/metrics", tag = "health", responses(
    (status = 200, description = "Prometheus text format", content_type = "text/plain", body = String),
    (status = 500, description = "Metrics could not be read", body = api::Problem, content_type = "application/problem+json"),
))]
async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let counts = store::job_counts(&state.db).await?;
    let mut r = state.metrics.render(&counts).into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    Ok(r)
}
