//! Conversion of stored rows into the wire types the API answers.

use crate::db::rfc3339;
use crate::store::{ArtifactRow, JobRow};

/// The wire job of a row and its published artifacts.
pub fn job_view(row: &JobRow, artifacts: &[ArtifactRow]) -> api::Job {
    let status = row.status;
    let error = row.error_code.as_ref().map(|code| api::JobError {
        code: code.clone(),
        message: row.error_message.clone().unwrap_or_default(),
        report: row.error_report.clone(),
    });
    api::Job {
        id: row.id,
        status,
        created_at: rfc3339(row.created_at),
        updated_at: rfc3339(row.updated_at),
        started_at: row.started_at.map(rfc3339),
        finished_at: row.finished_at.map(rfc3339),
        attempt: row.attempt.clamp(0, u32::MAX as i64) as u32,
        cancel_requested: row.cancel_requested,
        progress: row.progress.clone(),
        params: row.params.clone(),
        mesh: api::MeshInfo {
            file_name: row.mesh_file_name.clone(),
            size_bytes: row.mesh_size.max(0) as u64,
            sha256: row.mesh_sha256.clone(),
            vertices: row.mesh_vertices.max(0) as u64,
            faces: row.mesh_faces.max(0) as u64,
        },
        webhook_url: row.webhook_url.clone(),
        artifacts: if status == api::JobStatus::Succeeded {
            artifacts
                .iter()
                .map(|a| api::ArtifactInfo {
                    name: a.name.clone(),
                    media_type: a.media_type.clone(),
                    size_bytes: a.size_bytes.max(0) as u64,
                    sha256: a.sha256.clone(),
                    href: format!("/v1/jobs/{}/artifacts/{}", row.id, a.name),
                })
                .collect()
        } else {
            Vec::new()
        },
        verification: if status == api::JobStatus::Succeeded {
            row.verification.clone()
        } else {
            None
        },
        error: if status == api::JobStatus::Queued || status == api::JobStatus::Running {
            None
        } else {
            error
        },
    }
}
