//! `POST /v1/analyses`: the feasibility analysis of a surface, answered at once, with the per-vertex fields a viewer colours it by.

use axum::extract::multipart::MultipartRejection;
use axum::extract::{Multipart, State};
use axum::http::StatusCode;
use axum::routing::post;
use axum::{Json, Router};

use super::jobs::{checked_params, rejected_input};
use super::multipart::read_submission;
use super::responses::{
    BadRequest, PayloadTooLarge, Unauthorized, Unprocessable, UnsupportedMediaType,
};
use super::{AppState, Auth};
use crate::error::ApiError;

/// The analysis endpoint.
pub fn router() -> Router<AppState> {
    Router::new().route("/v1/analyses", post(create_analysis))
}

/// The OpenAPI paths and schemas of this module.
#[derive(utoipa::OpenApi)]
#[openapi(
    paths(create_analysis),
    components(schemas(api::SurfaceAnalysis, api::AnalysedSurface))
)]
pub struct Doc;

/// Analyse a surface now: validation, orientation, repair, flattening and the scale verdict.
///
/// The same multipart body as `POST /v1/jobs` (`mesh`, optional `params`), the same limits and
/// the same errors; nothing is stored. An infeasible surface is a 200 answer with
/// `feasible: false`: the report says why and where.
#[utoipa::path(
    post, path = "/v1/analyses", tag = "analyses",
    request_body(content = super::multipart::JobSubmission, content_type = "multipart/form-data", description = "`mesh` file part or `tube` JSON part, and optional `params` JSON part, as for a job (`webhook_url` is refused)."),
    responses(
        (status = 200, description = "The analysis, feasible or not", body = api::SurfaceAnalysis),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 413, response = PayloadTooLarge),
        (status = 415, response = UnsupportedMediaType),
        (status = 422, response = Unprocessable),
    )
)]
async fn create_analysis(
    State(state): State<AppState>,
    Auth(_tenant): Auth,
    multipart: Result<Multipart, MultipartRejection>,
) -> Result<Json<api::SurfaceAnalysis>, ApiError> {
    let submission = read_submission(multipart, &state.limits).await?;
    if submission.webhook_url.is_some() {
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            "unknown_part",
            "webhook_url",
            "an analysis is answered at once; `webhook_url` belongs to `POST /v1/jobs`",
        ));
    }
    let (_, params) = checked_params(&submission, &state.limits)?;
    let kind = submission.kind;
    let (analysis, fields) = tokio::task::spawn_blocking(move || {
        solver::pipeline::analyze_with_fields(
            submission
                .kind
                .source(&submission.mesh, submission.file_name.as_deref()),
            &params,
            &solver::progress::Monitor::silent(),
        )
    })
    .await
    .map_err(|e| ApiError::task("the analysis", e))?
    .map_err(|e| rejected_input(e, kind))?;
    let report =
        serde_json::to_value(&analysis.report).map_err(|e| ApiError::Internal(e.into()))?;
    let index = |v: usize| v as u64;
    Ok(Json(api::SurfaceAnalysis {
        feasible: analysis.feasible,
        summary: analysis.summary,
        report,
        surface: api::AnalysedSurface {
            positions_mm: fields.positions_mm.iter().map(|p| p.to_array()).collect(),
            faces: fields.faces.iter().map(|f| f.map(index)).collect(),
            log_scale: fields.log_scale,
            mean_curvature_per_mm: fields.mean_curvature_per_mm,
            repaired_vertices: fields.repaired_vertices.into_iter().map(index).collect(),
        },
    }))
}
