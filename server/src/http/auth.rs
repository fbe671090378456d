//! Authentication: the `Auth` extractor resolves `Authorization: Bearer <key>` to its tenant.

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

use super::AppState;
use crate::error::ApiError;
use crate::store::{self, Tenant};

/// The authenticated tenant of a request.
pub struct Auth(pub Tenant);

impl FromRequestParts<AppState> for Auth {
    type Rejection = Response;

    async fn from_request_parts(
        parts: &mut Parts,
        state: &AppState,
    ) -> Result<Self, Self::Rejection> {
        let key = bearer_key(parts).map_err(unauthorized)?;
        match store::tenant_by_key(&state.db, key).await {
            Ok(Some(tenant)) => Ok(Auth(tenant)),
            Ok(None) => Err(unauthorized("unknown API key")),
            Err(e) => Err(ApiError::from(e).into_response()),
        }
    }
}

/// The key of the `Authorization: Bearer <key>` header, or why there is none.
fn bearer_key(parts: &Parts) -> Result<&str, &'static str> {
    let Some(value) = parts.headers.get(header::AUTHORIZATION) else {
        return Err("send the API key as `Authorization: Bearer <key>`");
    };
    value
        .to_str()
        .ok()
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim)
        .filter(|k| !k.is_empty())
        .ok_or("the Authorization header must be `Bearer <key>`")
}

/// A 401 problem with the `WWW-Authenticate` challenge.
fn unauthorized(detail: &str) -> Response {
    let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "unauthorized", detail).into_response();
    r.headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    r
}
