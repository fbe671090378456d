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

/// Runs every stage that exists on the mesh in `input` (format detected from `file_name`
/// and the bytes) and returns the artifacts.
pub fn design(input: &[u8], file_name: Option<&str>, params: &DesignParams, monitor: &Monitor) -> Result<Design, DesignError> {
    params.validate()?;
    monitor.check()?;
    let _ = (input, file_name);
    Ok(Design { artifacts: Vec::new() })
}
