//! The OpenAPI 3.1 document (`GET /openapi.json`): every resource module's paths merged with the
//! shared schemas, the shared problem responses and the bearer scheme.

use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use utoipa::OpenApi;

use super::AppState;
use super::responses::{
    BadRequest, Conflict, InternalError, NotFound, PayloadTooLarge, TooManyRequests, Unauthorized,
    Unavailable, Unprocessable, UnsupportedMediaType,
};

/// The document endpoint.
pub fn router() -> Router<AppState> {
    Router::new().route("/openapi.json", get(openapi_json))
}

#[derive(OpenApi)]
#[openapi(
    info(title = "auxetic design service", description = "Design programmable auxetic surfaces: submit a mesh, follow progress, download the cut pattern."),
    components(
        schemas(api::Job, api::JobPage, api::Problem, api::DesignParams, api::Progress, api::StatusEvent, api::ReconnectEvent, api::Health, solver::report::DesignReport, solver::report::AnalysisReport),
        responses(BadRequest, Unauthorized, NotFound, Conflict, PayloadTooLarge, UnsupportedMediaType, Unprocessable, TooManyRequests, InternalError, Unavailable),
    ),
    modifiers(&BearerAuth),
    security(("bearer" = []))
)]
struct Root;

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

/// The whole document: the root with every resource's paths. Health and the document itself are
/// open; every /v1 endpoint needs the key. (`/metrics` is on its own listener, not here.)
pub fn document() -> utoipa::openapi::OpenApi {
    let mut doc = Root::openapi();
    for paths in [
        super::jobs::Doc::openapi(),
        super::events::Doc::openapi(),
        super::artifacts::Doc::openapi(),
        super::health::Doc::openapi(),
        super::analyses::Doc::openapi(),
    ] {
        doc.merge(paths);
    }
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
    doc
}

/// The document as served: `document()` with the limits of this server written into the
/// schemas, so that the document and the checks agree whatever the configuration.
pub fn served_document(limits: &super::Limits) -> serde_json::Value {
    let mut doc = serde_json::to_value(document()).unwrap_or_default();
    if let Some(triangles) =
        doc.pointer_mut("/components/schemas/DesignParams/properties/triangles_target")
    {
        triangles["maximum"] = limits.triangles_max.into();
    }
    if let Some(url) = doc.pointer_mut("/components/schemas/JobSubmission/properties/webhook_url") {
        url["maxLength"] = crate::webhook_url::WEBHOOK_URL_BYTES_MAX.into();
    }
    doc
}

async fn openapi_json(State(state): State<AppState>) -> Response {
    let mut r = Json(served_document(&state.limits)).into_response();
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}
