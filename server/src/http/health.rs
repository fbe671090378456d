//! Health: `/livez` and `/readyz`, open without an API key. (`/metrics` has a listener of its
//! own: `crate::metrics`.)

use axum::extract::State;
use axum::http::StatusCode;
use axum::routing::get;
use axum::{Json, Router};

use super::AppState;
use super::responses::Unavailable;
use crate::error::ApiError;

/// The health endpoints.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/livez", get(livez))
        .route("/readyz", get(readyz))
}

/// The OpenAPI paths of this module.
#[derive(utoipa::OpenApi)]
#[openapi(paths(livez, readyz))]
pub struct Doc;

/// Liveness: the process serves HTTP.
#[utoipa::path(get, path = "/livez", tag = "health", responses((status = 200, description = "Alive", body = api::Health)))]
async fn livez() -> Json<api::Health> {
    Json(api::Health {
        status: "ok".into(),
    })
}

/// Readiness: the process is not shutting down, and the database and the object store answer.
///
/// From SIGTERM until the process exits it answers 503 (`shutting_down`) while the rest of the
/// API keeps answering, so that a load balancer stops sending new requests before the listener
/// closes.
#[utoipa::path(get, path = "/readyz", tag = "health", responses(
    (status = 200, description = "Ready", body = api::Health),
    (status = 503, response = Unavailable),
))]
async fn readyz(State(state): State<AppState>) -> Result<Json<api::Health>, ApiError> {
    if *state.shutdown.borrow() {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "shutting_down",
            "this process is shutting down; send requests to another one",
        ));
    }
    let unavailable = |what: &str, e: &dyn std::fmt::Display| {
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
        .map_err(|e| unavailable("database", &e))?;
    state
        .storage
        .ping()
        .await
        .map_err(|e| unavailable("object store", &e))?;
    Ok(Json(api::Health {
        status: "ready".into(),
    }))
}
