//! The HTTP API: one module per resource, each with its own `router()`, merged here with the
//! limits, the problem+json conversion of every plain error, tracing and request ids.

pub mod analyses;
pub mod artifacts;
pub mod auth;
pub mod events;
pub mod health;
pub mod jobs;
pub mod multipart;
pub mod openapi;
pub mod responses;
pub mod web;

use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::Response;

use crate::db::Db;
use crate::error::{ApiError, code_of_status, problem, problem_response};
use crate::hub::Hub;
use crate::storage::Storage;

pub use auth::Auth;

/// The default largest `triangles_target` of the service: the solver accepts up to
/// `solver::params::TRIANGLES_TARGET_MAX` locally, but a shared service keeps jobs to minutes.
pub const TRIANGLES_MAX_DEFAULT: u64 = 200_000;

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
    pub limits: Limits,
    /// Which networks webhook URLs may point at.
    pub webhook_policy: crate::webhook_url::WebhookPolicy,
    /// Becomes true when the process shuts down; open event streams end then.
    pub shutdown: tokio::sync::watch::Receiver<bool>,
    /// Test only: the input check of a submission waits this long first, so that tests can hang
    /// up or kill the process while a submission is being checked.
    pub test_check_delay_ms: u64,
}

/// The router with every resource's routes, the limits and the error conversion.
pub fn router(state: AppState) -> Router {
    let body_limit = state.limits.body_bytes_max;
    Router::new()
        .merge(jobs::router())
        .merge(events::router())
        .merge(artifacts::router())
        .merge(openapi::router())
        .merge(health::router())
        .merge(analyses::router())
        .merge(web::router())
        .route_layer(axum::middleware::from_fn(crate::metrics::observe_request))
        .fallback(fallback)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(body_limit))
        .layer(tower_http::limit::RequestBodyLimitLayer::new(body_limit.saturating_add(64 * 1024)))
        .layer(axum::middleware::map_response(|r: Response| async move {
            let r = problem_for_plain_errors(r);
            crate::metrics::count_response(r.status().as_u16());
            r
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

/// The `Location` of a job.
pub fn job_location(id: &str) -> HeaderValue {
    HeaderValue::from_str(&format!("/v1/jobs/{id}"))
        .unwrap_or_else(|_| HeaderValue::from_static("/v1/jobs"))
}
