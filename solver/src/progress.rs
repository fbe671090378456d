//! Progress reporting and cooperative cancellation shared by every solver stage.

use std::sync::atomic::{AtomicBool, Ordering};

/// The pipeline stages, in the order they run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    Read,
    Validate,
    Orient,
    Repair,
    Flatten,
    Lattice,
    Optimize3d,
    Optimize2d,
    Simulate,
    Export,
}

impl Stage {
    /// Every stage, in the order a design runs them.
    pub const ALL: [Stage; 10] = [
        Stage::Read,
        Stage::Validate,
        Stage::Orient,
        Stage::Repair,
        Stage::Flatten,
        Stage::Lattice,
        Stage::Optimize3d,
        Stage::Optimize2d,
        Stage::Simulate,
        Stage::Export,
    ];

    /// The stable snake_case name used in reports, progress lines and the API.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Read => "read",
            Stage::Validate => "validate",
            Stage::Orient => "orient",
            Stage::Repair => "repair",
            Stage::Flatten => "flatten",
            Stage::Lattice => "lattice",
            Stage::Optimize3d => "optimize_3d",
            Stage::Optimize2d => "optimize_2d",
            Stage::Simulate => "simulate",
            Stage::Export => "export",
        }
    }
}

/// One progress report: which stage, how far (0 to 1), and for iterative stages the
/// iteration number and current residual.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    pub stage: Stage,
    pub fraction: f64,
    pub iteration: Option<usize>,
    pub residual: Option<f64>,
}

/// The run was cancelled through the monitor's flag: the one cancellation of every stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("cancelled")]
pub struct Cancelled;

/// Why a cancellable stage stopped short: its own typed failure, or the cancellation.
///
/// Stage errors carry no cancellation of their own, so a caller tells the two apart by this
/// type alone, whichever stage ran.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Stop<E> {
    #[error(transparent)]
    Failed(E),
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

/// A stage's own failure type, so that `?` lifts it into `Stop` (a blanket conversion from
/// every type would overlap the one from `Cancelled`), with its stable code.
pub trait StageError {
    /// Stable snake_case code for the API and the command line's JSON output.
    fn code(&self) -> &'static str;
}

impl<E: StageError> From<E> for Stop<E> {
    fn from(e: E) -> Self {
        Stop::Failed(e)
    }
}

impl<E> Stop<E> {
    /// The same stop with the failure converted, for a stage that runs another inside it.
    pub fn map<F>(self, f: impl FnOnce(E) -> F) -> Stop<F> {
        match self {
            Stop::Failed(e) => Stop::Failed(f(e)),
            Stop::Cancelled(c) => Stop::Cancelled(c),
        }
    }
}

/// What every stage receives: a progress sink and a cancellation flag.
///
/// Stages call `check` in every loop so that a cancellation reaches them within one
/// iteration; the callback must be cheap because it is called from inner loops.
pub struct Monitor<'a> {
    callback: &'a (dyn Fn(&Progress) + Sync),
    cancel: &'a AtomicBool,
}

impl<'a> Monitor<'a> {
    pub fn new(callback: &'a (dyn Fn(&Progress) + Sync), cancel: &'a AtomicBool) -> Self {
        Self { callback, cancel }
    }

    /// A monitor that reports nowhere and is never cancelled (tests, benchmarks).
    pub fn silent() -> Monitor<'static> {
        static NEVER: AtomicBool = AtomicBool::new(false);
        fn ignore(_: &Progress) {}
        Monitor {
            callback: &ignore,
            cancel: &NEVER,
        }
    }

    /// The same cancellation flag without reports: for inner solves whose per-iteration
    /// progress would drown the outer loop's.
    pub fn quiet(&self) -> Monitor<'a> {
        fn ignore(_: &Progress) {}
        Monitor {
            callback: &ignore,
            cancel: self.cancel,
        }
    }

    pub fn report(
        &self,
        stage: Stage,
        fraction: f64,
        iteration: Option<usize>,
        residual: Option<f64>,
    ) {
        (self.callback)(&Progress {
            stage,
            fraction: fraction.clamp(0.0, 1.0),
            iteration,
            residual,
        });
    }

    /// Fails with `Cancelled` once the flag is set.
    pub fn check(&self) -> Result<(), Cancelled> {
        if self.cancel.load(Ordering::Relaxed) {
            Err(Cancelled)
        } else {
            Ok(())
        }
    }
}
