//! The multipart body of a job submission: which parts exist, their limits, and their reading.
//!
//! The input is a `mesh` file part or a `tube` JSON part (a stent described by its
//! centreline and radii); a new input part is one more arm in `read_submission`, one more
//! `InputKind` and one more field in `JobSubmission`.

use axum::extract::Multipart;
use axum::extract::multipart::{MultipartError, MultipartRejection};
use axum::http::StatusCode;
use bytes::Bytes;

use super::Limits;
use crate::error::ApiError;
use crate::store::InputKind;

/// The multipart form of a submission, for the OpenAPI document.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct JobSubmission {
    /// The surface: OBJ, STL (ascii or binary), PLY or glTF/GLB. Give this or `tube`.
    #[schema(value_type = Option<String>, format = Binary)]
    mesh: Option<Vec<u8>>,
    /// Instead of `mesh`, a tube (stent) as JSON, sent as `application/json`:
    /// `{"centreline_mm": [[x, y, z], ...], "radius_mm": [r per point], "ends":
    /// "keep_length" | "straight", "segments_around": n}` (the last two optional). The service
    /// builds the tube mesh itself. It is checked before queuing, each failure a 422 with its
    /// own code: `tube_radius_not_positive`, `tube_radius_slope` (|dr/ds| >= 1),
    /// `tube_bend_too_sharp` (bend radius below twice the tube radius, as at a kink),
    /// `tube_self_intersection`, `tube_scale_ratio` (the estimated scale ratio above
    /// `scale_ratio_max`), `tube_invalid`, `tube_too_few_points`, `tube_radius_count`,
    /// `tube_non_finite`, `tube_repeated_point`, `tube_segments_around`.
    #[schema(value_type = Option<Object>)]
    tube: Option<serde_json::Value>,
    /// Design parameters as JSON; every field optional.
    params: Option<api::DesignParams>,
    /// http(s) URL, at most 2048 bytes, that receives the signed terminal-state webhook; it must
    /// point at a public address unless the server allows private networks. A delivery is tried
    /// up to 12 times (5 s, doubling, to 10 minutes) until a 2xx answer.
    webhook_url: Option<String>,
}

/// One submission read from the multipart body.
pub struct Submission {
    /// Which part the input came from.
    pub kind: InputKind,
    /// The input's bytes: the mesh file or the tube JSON.
    pub mesh: Bytes,
    pub file_name: Option<String>,
    /// The `params` part, absent when it was missing, empty or JSON `null`.
    pub params_json: Option<Bytes>,
    pub webhook_url: Option<String>,
}

/// Reads every part of the body, refusing unknown and repeated parts, a missing or empty
/// input, and a `mesh` together with a `tube`.
pub async fn read_submission(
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
    let mut mesh: Option<(Bytes, Option<String>)> = None;
    let mut tube: Option<(Bytes, Option<String>)> = None;
    let mut params_json = None;
    let mut webhook_url = None;
    let mut seen: Vec<String> = Vec::new();
    while let Some(field) = multipart.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or("").to_string();
        // A repeated part would otherwise silently replace the first one.
        if seen.contains(&name) {
            return Err(duplicate_part(&name));
        }
        seen.push(name.clone());
        match name.as_str() {
            "mesh" => {
                let file_name = field.file_name().map(str::to_string);
                let bytes = field.bytes().await.map_err(multipart_error)?;
                mesh = Some((checked_mesh_bytes(bytes, limits, "mesh")?, file_name));
            }
            "tube" => {
                let file_name = field.file_name().map(str::to_string);
                let bytes = field.bytes().await.map_err(multipart_error)?;
                tube = Some((checked_mesh_bytes(bytes, limits, "tube")?, file_name));
            }
            "params" => params_json = params_part(field.bytes().await.map_err(multipart_error)?),
            "webhook_url" => webhook_url = Some(field.text().await.map_err(multipart_error)?),
            other => return Err(unknown_part(other)),
        }
    }
    let (kind, mesh, file_name) = match (mesh, tube) {
        (Some(_), Some(_)) => {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "mesh_and_tube",
                "tube",
                "send either a `mesh` file part or a `tube` JSON part, not both",
            ));
        }
        (Some((mesh, file_name)), None) => (InputKind::Mesh, mesh, file_name),
        (None, Some((tube, file_name))) => (InputKind::Tube, tube, file_name),
        (None, None) => {
            return Err(ApiError::field(
                StatusCode::UNPROCESSABLE_ENTITY,
                "missing_mesh",
                "mesh",
                "the `mesh` file part (or a `tube` JSON part) is missing",
            ));
        }
    };
    if mesh.is_empty() {
        let part = kind.name();
        return Err(ApiError::field(
            StatusCode::UNPROCESSABLE_ENTITY,
            if kind == InputKind::Tube {
                "empty_tube"
            } else {
                "empty_mesh"
            },
            part,
            format!("the `{part}` part is empty"),
        ));
    }
    Ok(Submission {
        kind,
        mesh,
        file_name,
        params_json,
        webhook_url,
    })
}

/// The input part's bytes when they are within the limit.
fn checked_mesh_bytes(bytes: Bytes, limits: &Limits, part: &str) -> Result<Bytes, ApiError> {
    if bytes.len() > limits.mesh_bytes_max {
        return Err(ApiError::field(
            StatusCode::PAYLOAD_TOO_LARGE,
            "mesh_too_large",
            part,
            format!(
                "the {part} has {} bytes; the limit is {}",
                bytes.len(),
                limits.mesh_bytes_max
            ),
        ));
    }
    Ok(bytes)
}

/// The `params` JSON, or none: JSON `null` and an empty part mean "no parameters", as the
/// schema's nullable `params` says.
fn params_part(bytes: Bytes) -> Option<Bytes> {
    let text = String::from_utf8_lossy(&bytes);
    let text = text.trim();
    (!(text.is_empty() || text == "null")).then_some(bytes)
}

fn unknown_part(name: &str) -> ApiError {
    ApiError::field(
        StatusCode::UNPROCESSABLE_ENTITY,
        "unknown_part",
        name,
        format!(
            "unknown multipart part {name:?}; the parts are `mesh` (file) or `tube` (JSON), `params` (JSON) and `webhook_url`"
        ),
    )
}

fn duplicate_part(name: &str) -> ApiError {
    ApiError::field(
        StatusCode::UNPROCESSABLE_ENTITY,
        "duplicate_part",
        name,
        format!("the multipart part {name:?} appears more than once; send each part once"),
    )
}

fn multipart_error(e: MultipartError) -> ApiError {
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
