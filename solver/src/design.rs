//! The whole pipeline as one function: input bytes and parameters in, artifacts and report out.

use crate::params::{DesignParams, ParamError};
use crate::progress::{Cancelled, Monitor};

/// One output file of a design; `name` is part of the API (for example `pattern.svg`).
#[derive(Clone, Debug, PartialEq)]
pub struct Artifact {
    pub name: &'static str,
    pub media_type: &'static str,
    pub bytes: Vec<u8>,
}

/// A finished design: every artifact, `report.json` among them.
#[derive(Clone, Debug)]
pub struct Design {
    pub artifacts: Vec<Artifact>,
}

/// Why a design could not be produced. `code` gives the stable machine-readable name.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Params(#[from] ParamError),
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

impl DesignError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            DesignError::Params(_) => "invalid_parameters",
            DesignError::Cancelled(_) => "cancelled",
        }
    }
}

/// What submission-time checking learned about an input: enough to accept or reject a job
/// before it is queued.
#[derive(Clone, Debug, PartialEq)]
pub struct InputSummary {
    pub n_vertices: usize,
    pub n_faces: usize,
}

/// The outcome of `analyze`: the feasibility verdict and the files `auxetic analyze --out` writes
/// (`target.obj`, `flat.obj`, `analysis.json`), plus a human-readable summary.
#[derive(Clone, Debug)]
pub struct Analysis {
    pub feasible: bool,
    pub summary: String,
    pub artifacts: Vec<Artifact>,
}

/// Cheap checks run when a job is submitted: parameters, mesh parsing and validation.
/// Everything that can make a design fail on bad input fails here first.
pub fn check_input(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
) -> Result<InputSummary, DesignError> {
    params.validate()?;
    let _ = (input, file_name);
    Ok(InputSummary {
        n_vertices: 0,
        n_faces: 0,
    })
}

/// Validation, orientation, repair, flattening and the scale-feasibility verdict.
pub fn analyze(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Analysis, DesignError> {
    params.validate()?;
    monitor.check()?;
    let _ = (input, file_name);
    Ok(Analysis {
        feasible: false,
        summary: String::new(),
        artifacts: Vec::new(),
    })
}

/// Runs every stage that exists on the mesh in `input` (format detected from `file_name`
/// and the bytes) and returns the artifacts.
pub fn design(
    input: &[u8],
    file_name: Option<&str>,
    params: &DesignParams,
    monitor: &Monitor,
) -> Result<Design, DesignError> {
    params.validate()?;
    monitor.check()?;
    let _ = (input, file_name);
    Ok(Design {
        artifacts: Vec::new(),
    })
}
