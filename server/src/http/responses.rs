//! The problem+json error responses the OpenAPI document shares between endpoints, declared once.
//!
//! Each is registered under `components.responses` and referenced by status from the paths, so a
//! changed description or media type changes every endpoint at once.

use utoipa::ToResponse;

/// Malformed request: the problem's `code` and `field` say what.
#[derive(ToResponse)]
#[response(
    description = "Malformed request: the problem's `code` and `field` say what",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct BadRequest(api::Problem);

/// Missing or unknown API key.
#[derive(ToResponse)]
#[response(
    description = "Missing or unknown API key",
    content_type = "application/problem+json",
    headers(("WWW-Authenticate" = String, description = "`Bearer`"))
)]
#[allow(dead_code)]
pub struct Unauthorized(api::Problem);

/// No such job (or artifact) for this tenant.
#[derive(ToResponse)]
#[response(
    description = "No such job (or artifact) for this tenant",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct NotFound(api::Problem);

/// The request conflicts with the job's state; the problem's `code` says how.
#[derive(ToResponse)]
#[response(
    description = "The request conflicts with the job's or the idempotency key's state; the problem's `code` says how",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct Conflict(api::Problem);

/// The request body or the mesh part is larger than this server accepts.
#[derive(ToResponse)]
#[response(
    description = "Body or mesh too large",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct PayloadTooLarge(api::Problem);

/// The body is not multipart/form-data.
#[derive(ToResponse)]
#[response(
    description = "Not multipart/form-data",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct UnsupportedMediaType(api::Problem);

/// Invalid mesh, parameters or query; the problem's `field` names the culprit.
#[derive(ToResponse)]
#[response(
    description = "Invalid mesh, parameters or query; the problem's `field` names the culprit",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct Unprocessable(api::Problem);

/// Too many active jobs for the tenant.
#[derive(ToResponse)]
#[response(
    description = "Too many queued or running jobs for the tenant",
    content_type = "application/problem+json",
    headers(("Retry-After" = u64, description = "Seconds to wait before retrying"))
)]
#[allow(dead_code)]
pub struct TooManyRequests(api::Problem);

/// The server failed; the error is logged.
#[derive(ToResponse)]
#[response(
    description = "The server failed; the error is logged",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct InternalError(api::Problem);

/// A dependency does not answer, or the process is shutting down.
#[derive(ToResponse)]
#[response(
    description = "A dependency does not answer",
    content_type = "application/problem+json"
)]
#[allow(dead_code)]
pub struct Unavailable(api::Problem);
