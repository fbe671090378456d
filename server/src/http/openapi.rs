//! The OpenAPI 3.1 document (`GET /openapi.json`): every resource module's paths merged with the
//! shared schemas, the shared problem responses and the bearer scheme.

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
        schemas(api::Job, api::JobPage, api::Problem, api::DesignParams, api::Progress, api::StatusEvent, api::ReconnectEvent, api::Health),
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

/// The whole document: the root with every resource's paths. Health, metrics and the document
/// itself are open; every /v1 endpoint needs the key.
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

async fn openapi_json() -> Response {
    let mut r = Json(document()).into_response();
    r.headers_mut()
        .insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}
