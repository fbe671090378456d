//! The pipeline's one error: a variant per way a stage fails, each carrying its data, and the cancellation.

use crate::analysis::annulus::PeriodicFlattenError;
use crate::analysis::cones::ConeError;
use crate::analysis::flatten::FlattenError;
use crate::analysis::orientation::GravityError;
use crate::analysis::repair::RepairError;
use crate::export::ExportError;
use crate::input::validate::InputError;
use crate::linkage::LinkageError;
use crate::linkage::deployed::Optimize3dError;
use crate::linkage::kagome::KagomeError;
use crate::linkage::lattice::LatticeError;
use crate::linkage::lift::LiftError;
use crate::linkage::quotient::QuotientError;
use crate::linkage::rest::Rest2dError;
use crate::linkage::snap::SnapError;
use crate::mesh::topology::TopologyError;
use crate::params::ParamError;
use crate::pipeline::Analysis;
use crate::progress::{Cancelled, StageError, Stop};
use crate::simulation::SimulationError;

/// Why a design could not be produced. `code` gives the stable machine-readable name and
/// `is_cancelled` tells a cancellation from a failure, whichever stage was running.
#[derive(Debug, thiserror::Error)]
pub enum DesignError {
    #[error(transparent)]
    Params(#[from] ParamError),
    /// The bytes could not be read as a mesh, or the mesh is not one the pipeline takes.
    #[error(transparent)]
    Input(#[from] InputError),
    #[error("the surface could not be re-oriented: {0}")]
    Orientation(#[from] TopologyError),
    /// Gravity deployment on a surface that does not hang below its support.
    #[error(transparent)]
    Gravity(#[from] GravityError),
    #[error(transparent)]
    Repair(#[from] RepairError),
    #[error(transparent)]
    Flatten(#[from] FlattenError),
    /// A tube's flat periodic strip could not be made.
    #[error(transparent)]
    PeriodicFlatten(#[from] PeriodicFlattenError),
    /// The disk could not be flattened with its cones (cones placed wrongly are `Params`).
    #[error(transparent)]
    Cones(ConeError),
    /// The surface cannot be realised by the linkage; the analysis says why and where.
    #[error("{}", .0.summary)]
    Infeasible(Box<Analysis>),
    #[error("cannot use the flattening: {0}")]
    Lift(#[from] LiftError),
    #[error("cannot build the lattice: {0}")]
    Lattice(#[from] LatticeError),
    #[error("cannot build the linkage: {0}")]
    Kagome(#[from] KagomeError),
    /// The stages made arrays that are not a linkage (a solver defect, not bad input).
    #[error("the linkage is malformed: {0}")]
    Linkage(#[from] LinkageError),
    #[error("cannot close the lattice around the tube: {0}")]
    Quotient(#[from] QuotientError),
    /// A closed surface's cone images could not be moved onto lattice nodes.
    #[error("cannot fit the lattice to the cones: {0}")]
    Snap(#[from] SnapError),
    #[error("deployed state: {0}")]
    Optimize3d(#[from] Optimize3dError),
    #[error("rest state: {0}")]
    Rest2d(#[from] Rest2dError),
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    #[error("fabrication output: {0}")]
    Export(#[from] ExportError),
    /// The monitor's flag was set; the stage that saw it stopped at its next check.
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

/// A cone on the boundary, two on one vertex or cones on a tube are the parameter's fault;
/// the rest is the flattening's.
impl From<ConeError> for DesignError {
    fn from(e: ConeError) -> Self {
        match e.as_param_error() {
            Some(p) => DesignError::Params(p),
            None => DesignError::Cones(e),
        }
    }
}

/// A stage's stop becomes its failure's variant, or the one cancellation.
impl<E> From<Stop<E>> for DesignError
where
    DesignError: From<E>,
{
    fn from(stop: Stop<E>) -> Self {
        match stop {
            Stop::Failed(e) => e.into(),
            Stop::Cancelled(c) => DesignError::Cancelled(c),
        }
    }
}

impl DesignError {
    /// Stable snake_case code for the API and the command line's JSON output.
    pub fn code(&self) -> &'static str {
        match self {
            DesignError::Params(e) => e.code(),
            DesignError::Input(e) => e.code(),
            DesignError::Orientation(e) => e.code(),
            DesignError::Gravity(e) => e.code(),
            DesignError::Repair(e) => e.code(),
            DesignError::Flatten(e) => e.code(),
            DesignError::PeriodicFlatten(e) => e.code(),
            DesignError::Cones(e) => e.code(),
            DesignError::Infeasible(_) => "infeasible_surface",
            DesignError::Lift(e) => e.code(),
            DesignError::Lattice(e) => e.code(),
            DesignError::Kagome(e) => e.code(),
            DesignError::Linkage(e) => e.code(),
            DesignError::Quotient(e) => e.code(),
            DesignError::Snap(_) => "linkage_failed",
            DesignError::Optimize3d(e) => e.code(),
            DesignError::Rest2d(e) => e.code(),
            DesignError::Simulation(e) => e.code(),
            DesignError::Export(e) => e.code(),
            DesignError::Cancelled(_) => "cancelled",
        }
    }

    /// True when the run stopped because it was cancelled, not because a stage failed.
    pub fn is_cancelled(&self) -> bool {
        matches!(self, DesignError::Cancelled(_))
    }
}
