//! The one `ApiError` of the HTTP layer and its mapping to RFC 9457 problem+json.

use api::{PROBLEM_MEDIA_TYPE, Problem};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// Every error an HTTP handler can answer. Internal errors are logged in full and shown to
/// clients only as `internal_error`.
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// A client error with its status, stable code, message and optionally the offending field.
    #[error("{code}: {detail}")]
    Client {
        status: StatusCode,
        code: &'static str,
        detail: String,
        field: Option<String>,
        retry_after_s: Option<u64>,
    },
    #[error("internal error: {0}")]
    Internal(#[from] InternalError),
}

/// What failed inside the server while answering a request; the client sees only
/// `internal_error`, the log the whole chain of sources.
#[derive(Debug, thiserror::Error)]
pub enum InternalError {
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error(transparent)]
    Storage(#[from] crate::storage::StorageError),
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    /// A blocking task (the solver's input check or analysis) panicked or was aborted.
    #[error("{task} did not finish")]
    Task {
        task: &'static str,
        #[source]
        source: tokio::task::JoinError,
    },
    #[error("cannot serialise a response: {0}")]
    Serialise(#[from] serde_json::Error),
    #[error("a response header is not valid: {0}")]
    Header(#[from] axum::http::header::InvalidHeaderValue),
}

/// An error with every source after it, for logs and stored messages (a refused webhook
/// address is the source of the source of a reqwest error).
pub fn with_sources(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, detail: impl Into<String>) -> Self {
        ApiError::Client {
            status,
            code,
            detail: detail.into(),
            field: None,
            retry_after_s: None,
        }
    }

    pub fn field(
        status: StatusCode,
        code: &'static str,
        field: impl Into<String>,
        detail: impl Into<String>,
    ) -> Self {
        ApiError::Client {
            status,
            code,
            detail: detail.into(),
            field: Some(field.into()),
            retry_after_s: None,
        }
    }

    pub fn not_found(what: &str) -> Self {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "not_found",
            format!("{what} not found"),
        )
    }

    /// The failure of a blocking task that panicked or was aborted.
    pub fn task(task: &'static str, source: tokio::task::JoinError) -> Self {
        ApiError::Internal(InternalError::Task { task, source })
    }

    pub fn with_retry_after(mut self, seconds: u64) -> Self {
        if let ApiError::Client { retry_after_s, .. } = &mut self {
            *retry_after_s = Some(seconds);
        }
        self
    }
}

impl From<sqlx::Error> for ApiError {
    fn from(e: sqlx::Error) -> Self {
        ApiError::Internal(e.into())
    }
}

impl From<crate::store::StoreError> for ApiError {
    fn from(e: crate::store::StoreError) -> Self {
        ApiError::Internal(e.into())
    }
}

impl From<crate::storage::StorageError> for ApiError {
    fn from(e: crate::storage::StorageError) -> Self {
        ApiError::Internal(e.into())
    }
}

/// The human title of a status code, used as the problem's `title`.
fn title_of(status: StatusCode) -> String {
    status.canonical_reason().unwrap_or("Error").to_string()
}

/// A problem document for `status` with a stable `code`.
pub fn problem(
    status: StatusCode,
    code: &str,
    detail: Option<String>,
    field: Option<String>,
) -> Problem {
    Problem {
        type_uri: format!("urn:auxetic:problem:{code}"),
        title: title_of(status),
        status: status.as_u16(),
        detail,
        code: code.to_string(),
        field,
        instance: None,
    }
}

/// Serialises a problem as an `application/problem+json` response.
pub fn problem_response(problem: &Problem) -> Response {
    let status = StatusCode::from_u16(problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let body = serde_json::to_vec(problem).unwrap_or_else(|_| b"{}".to_vec());
    let mut response = (status, body).into_response();
    response.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static(PROBLEM_MEDIA_TYPE),
    );
    response
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        match self {
            ApiError::Client {
                status,
                code,
                detail,
                field,
                retry_after_s,
            } => {
                let mut response = problem_response(&problem(status, code, Some(detail), field));
                if let Some(s) = retry_after_s
                    && let Ok(v) = HeaderValue::from_str(&s.to_string())
                {
                    response.headers_mut().insert(header::RETRY_AFTER, v);
                }
                response
            }
            ApiError::Internal(e) => {
                tracing::error!(error = with_sources(&e), "internal error");
                problem_response(&problem(
                    StatusCode::INTERNAL_SERVER_ERROR,
                    "internal_error",
                    Some("the server failed; the error is logged".into()),
                    None,
                ))
            }
        }
    }
}

/// The stable code for a status that reached the converting layer without a problem body
/// (axum's own rejections, tower-http's limits, method mismatches).
pub fn code_of_status(status: StatusCode) -> &'static str {
    match status {
        StatusCode::BAD_REQUEST => "bad_request",
        StatusCode::UNAUTHORIZED => "unauthorized",
        StatusCode::FORBIDDEN => "forbidden",
        StatusCode::NOT_FOUND => "not_found",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::NOT_ACCEPTABLE => "not_acceptable",
        StatusCode::REQUEST_TIMEOUT => "request_timeout",
        StatusCode::CONFLICT => "conflict",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::UNPROCESSABLE_ENTITY => "unprocessable_entity",
        StatusCode::TOO_MANY_REQUESTS => "too_many_requests",
        StatusCode::SERVICE_UNAVAILABLE => "service_unavailable",
        s if s.is_server_error() => "internal_error",
        _ => "error",
    }
}
