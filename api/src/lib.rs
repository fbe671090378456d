//! Wire types of the design service and a typed HTTP client.
//!
//! Every type here is what goes over HTTP as JSON; the server converts the parameters to the
//! solver's types in one place. Every request body type rejects unknown fields at every level so
//! that a misspelt parameter is an error naming the field, never a silently ignored setting.

pub mod client;
pub mod params;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use uuid::Uuid;

pub use client::{Client, ClientError, SubmitOptions};
pub use params::*;

/// The media type of every error body (RFC 9457).
pub const PROBLEM_MEDIA_TYPE: &str = "application/problem+json";

/// Lifecycle state of a job. `succeeded`, `failed` and `cancelled` are terminal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];

    /// The stable lower-case name, as stored and as sent.
    pub fn name(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub fn from_name(name: &str) -> Option<JobStatus> {
        JobStatus::ALL.into_iter().find(|s| s.name() == name)
    }

    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }
}

/// How far a running job is: the current pipeline stage and, for iterative stages, the iteration
/// and residual.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Progress {
    /// Stable stage name: read, validate, orient, repair, flatten, lattice, optimize_3d, optimize_2d, simulate, export.
    pub stage: String,
    /// Fraction of the stage done, 0 to 1.
    pub fraction: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iteration: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual: Option<f64>,
}

/// One output file of a finished job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ArtifactInfo {
    /// File name, part of the API (for example `pattern.svg`).
    pub name: String,
    pub media_type: String,
    pub size_bytes: u64,
    /// Hex sha256 of the bytes; also the artifact's ETag.
    pub sha256: String,
    /// Path of the download, relative to the server.
    pub href: String,
}

/// The uploaded mesh as the server understood it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeshInfo {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file_name: Option<String>,
    pub size_bytes: u64,
    pub sha256: String,
    pub vertices: u64,
    pub faces: u64,
}

/// Why a job failed: a stable code, a message for people and, where the solver produced one, a
/// machine-readable report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobError {
    pub code: String,
    pub message: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<serde_json::Value>,
}

/// What the deployment check of a finished design proved: `verified` is true only when it
/// found a stable equilibrium within 0.001 of the bbox diagonal of the designed shape;
/// otherwise `warning` says what is missing (the same words as in `report.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Verification {
    pub verified: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warning: Option<String>,
}

/// A design job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Job {
    pub id: Uuid,
    pub status: JobStatus,
    /// RFC 3339 timestamps.
    pub created_at: String,
    pub updated_at: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started_at: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished_at: Option<String>,
    /// Number of attempts started so far (0 while first queued).
    pub attempt: u32,
    pub cancel_requested: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub progress: Option<Progress>,
    /// The parameters as submitted; omitted fields take the documented defaults.
    pub params: DesignParams,
    pub mesh: MeshInfo,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub webhook_url: Option<String>,
    /// The artifacts of the one attempt that completed; empty until the job has succeeded.
    pub artifacts: Vec<ArtifactInfo>,
    /// Present once the job has succeeded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub verification: Option<Verification>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<JobError>,
}

/// One page of jobs, newest first.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobPage {
    pub jobs: Vec<Job>,
    /// Pass as `page_token` to get the next page; absent on the last page.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub next_page_token: Option<String>,
}

/// The `data:` of a `status` server-sent event.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct StatusEvent {
    pub status: JobStatus,
    pub attempt: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<JobError>,
}

/// The `data:` of a `reconnect` server-sent event: the server is shutting down and ends the
/// stream before the job is done. Reconnect after `retry_ms` (through the load balancer, which
/// no longer routes to this server) with `Last-Event-ID` set to the last id received; nothing is
/// lost or repeated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReconnectEvent {
    /// Why the stream ends: `shutting_down`.
    pub reason: String,
    /// How long to wait before reconnecting, in milliseconds.
    pub retry_ms: u64,
}

/// One server-sent event of `GET /v1/jobs/{id}/events`, decoded.
#[derive(Clone, Debug, PartialEq)]
pub enum JobEvent {
    /// `event: status`, with its per-job sequence id.
    Status { seq: u64, data: StatusEvent },
    /// `event: progress`, with its per-job sequence id.
    Progress { seq: u64, data: Progress },
    /// `event: done`: the terminal job; the stream ends after it.
    Done(Box<Job>),
    /// `event: reconnect`: the server is shutting down; the stream ends after it, and the client
    /// resumes elsewhere with `Last-Event-ID`.
    Reconnect(ReconnectEvent),
}

/// An RFC 9457 problem document; every error the service answers has this body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// A URI naming the problem type (`about:blank` style URN with the code).
    #[serde(rename = "type")]
    pub type_uri: String,
    pub title: String,
    pub status: u16,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detail: Option<String>,
    /// Stable machine-readable snake_case code, for example `invalid_parameters`.
    pub code: String,
    /// The offending field as a dotted path, when one field is to blame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instance: Option<String>,
}

/// Liveness and readiness answers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Health {
    pub status: String,
}

/// The answer of `POST /v1/analyses`: the feasibility verdict of a surface and the per-vertex
/// fields it rests on, so a viewer can colour the surface and say where it fails.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SurfaceAnalysis {
    /// The scale ratio is within `scale_ratio_max` and, after repair, the mean curvature is
    /// positive everywhere inside.
    pub feasible: bool,
    /// The verdict and its figures in a few lines, as `auxetic analyze` prints them.
    pub summary: String,
    /// `analysis.json`, as `auxetic analyze --out` writes it and as a failed job's
    /// `error.report` carries it: `feasible`, `scale_ratio`, `scale` (with `ratio_max` and
    /// where u is least and most), `curvature`, `repair`, `flattening`, `warnings`.
    #[schema(value_type = Object)]
    pub report: serde_json::Value,
    pub surface: AnalysedSurface,
}

/// The repaired target surface of an analysis (the frame and units of a job's `target.obj`)
/// with one value per vertex.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AnalysedSurface {
    pub positions_mm: Vec<[f64; 3]>,
    /// Triangles as vertex indices, counter-clockwise seen from the outward (inflated) side.
    pub faces: Vec<[u64; 3]>,
    /// Log conformal scale u per vertex: the flat sheet is e^u times the surface there, and
    /// the scale ratio is exp(max u - min u).
    pub log_scale: Vec<f64>,
    /// Signed mean curvature of the repaired surface per millimetre; null on the boundary.
    pub mean_curvature_per_mm: Vec<Option<f64>>,
    /// Vertices the feasibility repair moved (the repaired region), ascending.
    pub repaired_vertices: Vec<u64>,
}
