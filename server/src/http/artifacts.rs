//! The artifact resource (`GET /v1/jobs/{id}/artifacts/{name}`): a published file of a
//! succeeded job, with its media type and its sha256 as ETag.

use axum::Router;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::jobs::load_job;
use super::responses::{NotFound, Unauthorized};
use super::{AppState, Auth};
use crate::error::ApiError;
use crate::store;

/// The artifact endpoint.
pub fn router() -> Router<AppState> {
    Router::new().route("/v1/jobs/{id}/artifacts/{name}", get(get_artifact))
}

/// The OpenAPI paths of this module.
#[derive(utoipa::OpenApi)]
#[openapi(paths(get_artifact))]
pub struct Doc;

/// True when `If-None-Match` names `etag` (or `*`).
fn etag_matches(headers: &HeaderMap, etag: &str) -> bool {
    headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| {
            v.split(',').any(|t| {
                let t = t.trim();
                t == "*" || t.trim_start_matches("W/") == etag
            })
        })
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
        (status = 200, description = "The file, with the media type its job lists: `pattern.svg` image/svg+xml, `pattern.dxf` application/dxf, `deployed.glb` model/gltf-binary, `target.obj` model/obj, `linkage.json` and `report.json` application/json; a tube also has its flat-sheet variant, `pattern_flat.svg` and `pattern_flat.dxf`",
            content(
                (Vec<u8> = "image/svg+xml"),
                (Vec<u8> = "application/dxf"),
                (Vec<u8> = "model/gltf-binary"),
                (Vec<u8> = "model/obj"),
                (serde_json::Value = "application/json"),
            ),
            headers(("ETag" = String, description = "Quoted sha256 of the bytes"))),
        (status = 304, description = "The client's copy is current"),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
    )
)]
async fn get_artifact(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path((id, name)): Path<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let row = load_job(&state, &tenant, &id).await?;
    let artifacts = store::artifacts_of(&state.db, &row.id.to_string()).await?;
    let artifact = artifacts
        .into_iter()
        .find(|a| a.name == name)
        .ok_or_else(|| ApiError::not_found("artifact"))?;
    let etag = format!("\"{}\"", artifact.sha256);
    let etag_value = HeaderValue::from_str(&etag).map_err(|e| ApiError::Internal(e.into()))?;
    if etag_matches(&headers, &etag) {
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
