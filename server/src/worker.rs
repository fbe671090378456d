//! Workers: claim a job, run the solver on a blocking thread, stream its progress, keep the lease,
//! publish artifacts and finish the attempt, all fenced by the attempt number.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bytes::Bytes;
use sha2::{Digest, Sha256};
use tokio::sync::{mpsc, watch};
use tracing::Instrument;

use crate::db::Db;
use crate::hub::{Hub, Wake};
use crate::metrics;
use crate::queue::{self, Claim, Heartbeat, Outcome};
use crate::storage::{self, Storage};
use crate::store::{self, ArtifactRow, InputKind, JobRow};

/// Worker settings.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// Number of jobs this process runs at once.
    pub concurrency: usize,
    pub lease_ms: i64,
    /// How often idle workers look for due jobs when no wake-up arrives.
    pub poll_ms: u64,
    /// First retry delay; doubles with every attempt.
    pub retry_base_ms: i64,
    /// How long running jobs may go on after shutdown starts before they are released.
    pub shutdown_grace: Duration,
    /// Shortest interval between two progress events of one job (stage changes always pass).
    pub progress_interval_ms: u64,
    /// How often a running attempt reads its job's cancellation flag, so that a cancel request
    /// reaches the solver within this interval rather than at the next heartbeat.
    pub cancel_poll_ms: u64,
    pub faces_max: usize,
    /// Test only: every stage, the queue wait before the pipeline (`read`) included, lasts at
    /// least this long after its first progress event, so that tests can cancel, stop or kill a
    /// job while a given stage runs. The pause ends early when the attempt is told to stop.
    pub test_stage_delay_ms: u64,
}

/// Everything a worker needs.
#[derive(Clone)]
pub struct WorkerContext {
    pub db: Db,
    pub storage: Storage,
    pub hub: Hub,
    pub config: WorkerConfig,
    /// Prefix of the worker ids of this process (host and process id).
    pub process_id: String,
}

/// Runs `config.concurrency` worker loops until `shutdown` becomes true; then running jobs get
/// the grace period and are released after it.
pub async fn run_workers(ctx: WorkerContext, shutdown: watch::Receiver<bool>) {
    let mut handles = Vec::new();
    for n in 0..ctx.config.concurrency.max(1) {
        let ctx = ctx.clone();
        let shutdown = shutdown.clone();
        let worker_id = format!("{}-{n}", ctx.process_id);
        handles.push(tokio::spawn(async move {
            worker_loop(ctx, worker_id, shutdown).await
        }));
    }
    for h in handles {
        let _ = h.await;
    }
}

async fn worker_loop(ctx: WorkerContext, worker_id: String, mut shutdown: watch::Receiver<bool>) {
    let mut wakes = ctx.hub.subscribe();
    let mut last_reap: Option<Instant> = None;
    loop {
        if *shutdown.borrow() {
            return;
        }
        if last_reap.is_none_or(|at| {
            at.elapsed() > Duration::from_millis(ctx.config.lease_ms.max(1000) as u64)
        }) {
            last_reap = Some(Instant::now());
            if let Err(e) = queue::reap_expired_jobs(&ctx.db).await {
                tracing::warn!(error = format!("{e:#}"), "reaping expired jobs failed");
            }
        }
        match queue::claim_next_job(&ctx.db, &worker_id, ctx.config.lease_ms).await {
            Ok(Some(claim)) => {
                ctx.hub.wake(Wake::Job(claim.job.id.to_string()));
                let span = tracing::info_span!("job", job_id = %claim.job.id, attempt = claim.lease.attempt, worker = %worker_id);
                run_attempt(&ctx, claim, shutdown.clone())
                    .instrument(span)
                    .await;
                continue;
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(error = format!("{e:#}"), "claiming a job failed"),
        }
        let poll = tokio::time::sleep(Duration::from_millis(ctx.config.poll_ms));
        tokio::select! {
            _ = poll => {}
            _ = shutdown.changed() => {}
            wake = wakes.recv() => {
                if matches!(wake, Err(tokio::sync::broadcast::error::RecvError::Closed)) {
                    return;
                }
            }
        }
    }
}

/// Runs one attempt to its end; every write it makes is fenced by `claim.lease`.
async fn run_attempt(ctx: &WorkerContext, claim: Claim, shutdown: watch::Receiver<bool>) {
    let started = Instant::now();
    metrics::count(metrics::ATTEMPTS_STARTED);
    tracing::info!("attempt started");
    let Claim { job, lease } = claim;
    let outcome = match prepared_input(ctx, &job).await {
        Ok((mesh, params)) => {
            match supervised_outcome(ctx, &job, &lease, mesh, params, shutdown).await {
                Some(outcome) => outcome,
                None => {
                    metrics::count(metrics::ATTEMPTS_LOST);
                    record_attempt_duration(started, "lost");
                    return;
                }
            }
        }
        Err(outcome) => outcome,
    };
    let outcome_name = outcome_name(&outcome);
    finish(ctx, &lease, outcome).await;
    record_attempt_duration(started, outcome_name);
}

fn record_attempt_duration(started: Instant, outcome: &'static str) {
    ::metrics::histogram!(metrics::ATTEMPT_DURATION, "outcome" => outcome)
        .record(started.elapsed().as_secs_f64());
}

/// What the solver thread answers.
type SolverResult = Result<solver::pipeline::Design, solver::pipeline::DesignError>;

/// The flags one attempt's tasks share.
#[derive(Clone, Default)]
struct AttemptFlags {
    /// Stops the solver at its next check (cancellation, lost lease, end of the grace period).
    cancel: Arc<AtomicBool>,
    /// The client asked to cancel the job: a stopped run ends `cancelled`, even when the grace
    /// period also ran out, since a cancelled job must not go back to the queue.
    cancel_requested: Arc<AtomicBool>,
    /// The attempt no longer holds the job: write nothing more.
    lost: Arc<AtomicBool>,
}

impl AttemptFlags {
    fn lose(&self) {
        self.lost.store(true, Ordering::Relaxed);
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// Records the client's cancel request and stops the solver, once.
    fn request_cancel(&self) {
        if !self.cancel_requested.swap(true, Ordering::Relaxed) {
            tracing::info!("cancellation requested; stopping the solver");
        }
        self.cancel.store(true, Ordering::Relaxed);
    }
}

/// Runs the solver beside the progress forwarder and the lease heartbeat and answers the outcome
/// to finish with, or `None` when the lease was lost (another attempt owns the job).
async fn supervised_outcome(
    ctx: &WorkerContext,
    job: &JobRow,
    lease: &queue::Lease,
    mesh: Bytes,
    params: solver::params::DesignParams,
    shutdown: watch::Receiver<bool>,
) -> Option<Outcome> {
    let flags = AttemptFlags::default();
    let (progress_tx, progress_rx) = mpsc::unbounded_channel::<api::Progress>();
    let solver = spawn_solver(
        ctx,
        (job.input_kind, mesh, job.mesh_file_name.clone()),
        params,
        flags.cancel.clone(),
        progress_tx,
    );
    // Progress forwarding runs beside the heartbeat so a slow database never stalls the solver.
    let forwarder = spawn_progress_forwarder(ctx, lease, progress_rx, &flags);
    let (result, released) = solver_result(ctx, lease, solver, &flags, shutdown).await;
    let _ = forwarder.await;
    if flags.lost.load(Ordering::Relaxed) {
        return None;
    }
    let stopped = if flags.cancel_requested.load(Ordering::Relaxed) {
        Stopped::Cancel
    } else if released {
        Stopped::HandBack
    } else {
        Stopped::No
    };
    Some(outcome_of(ctx, lease, result, stopped).await)
}

/// Whether this worker stopped the solver, and why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Stopped {
    No,
    /// The client cancelled the job.
    Cancel,
    /// The shutdown's grace period ran out.
    HandBack,
}

/// Starts the pipeline on a blocking thread; progress goes to `progress_tx`, throttled to the
/// configured interval except at stage changes.
fn spawn_solver(
    ctx: &WorkerContext,
    (kind, mesh, file_name): (InputKind, Bytes, Option<String>),
    params: solver::params::DesignParams,
    cancel: Arc<AtomicBool>,
    progress_tx: mpsc::UnboundedSender<api::Progress>,
) -> tokio::task::JoinHandle<SolverResult> {
    let interval = Duration::from_millis(ctx.config.progress_interval_ms);
    let delay = Duration::from_millis(ctx.config.test_stage_delay_ms);
    tokio::task::spawn_blocking(move || {
        let last: Mutex<Option<(solver::progress::Stage, Instant)>> = Mutex::new(None);
        let callback = |p: &solver::progress::Progress| {
            let stage_changed = {
                let Ok(mut last) = last.lock() else { return };
                let stage_changed = last.is_none_or(|(stage, _)| stage != p.stage);
                let due = last.is_none_or(|(_, at)| at.elapsed() >= interval);
                if stage_changed || due {
                    *last = Some((p.stage, Instant::now()));
                    let _ = progress_tx.send(api::Progress {
                        stage: p.stage.name().to_string(),
                        fraction: p.fraction,
                        iteration: p.iteration.map(|i| i as u64),
                        residual: p.residual.filter(|r| r.is_finite()),
                    });
                }
                stage_changed
            };
            // The pause comes after the stage's first event, so a client that saw the event
            // acts while that stage runs, and the stage's own next check sees the stop.
            if stage_changed {
                test_stage_pause(delay, &cancel);
            }
        };
        let monitor = solver::progress::Monitor::new(&callback, &cancel);
        if !delay.is_zero() {
            monitor.report(solver::progress::Stage::Read, 0.0, None, None);
            monitor.check()?;
        }
        solver::pipeline::design_source(kind.source(&mesh, file_name.as_deref()), &params, &monitor)
    })
}

/// Test only: sleeps `delay` in short slices, returning early once `stop` is set so that the
/// pause never delays a cancellation or a release.
fn test_stage_pause(delay: Duration, stop: &AtomicBool) {
    let until = Instant::now() + delay;
    while !stop.load(Ordering::Relaxed) {
        let left = until.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return;
        }
        std::thread::sleep(left.min(Duration::from_millis(10)));
    }
}

/// Writes every progress report as a fenced event; a stale attempt loses the job.
fn spawn_progress_forwarder(
    ctx: &WorkerContext,
    lease: &queue::Lease,
    mut progress_rx: mpsc::UnboundedReceiver<api::Progress>,
    flags: &AttemptFlags,
) -> tokio::task::JoinHandle<()> {
    let db = ctx.db.clone();
    let lease = lease.clone();
    let flags = flags.clone();
    let hub = ctx.hub.clone();
    tokio::spawn(async move {
        while let Some(p) = progress_rx.recv().await {
            match queue::append_progress(&db, &lease, &p).await {
                Ok(Some(_)) => {
                    metrics::count(metrics::PROGRESS_EVENTS);
                    hub.wake(Wake::Job(lease.job_id.clone()));
                }
                Ok(None) => flags.lose(),
                Err(e) => tracing::warn!(error = format!("{e:#}"), "writing progress failed"),
            }
        }
    })
}

/// Records the stage times of a finished design, as the solver measured them (`timings_s` of
/// `report.json`): its own clocks around each stage, free of the progress throttle. The stage
/// labels are the report's keys.
fn record_stage_durations(timings: &solver::report::DesignTimings) {
    let Ok(serde_json::Value::Object(timings)) = serde_json::to_value(timings) else {
        return;
    };
    for (stage, seconds) in timings {
        if let Some(seconds) = seconds.as_f64() {
            ::metrics::histogram!(metrics::STAGE_DURATION, "stage" => stage).record(seconds);
        }
    }
}

/// The solver's result once its thread ends. Meanwhile it reads the job's cancellation flag
/// every `cancel_poll_ms` (so a cancel request stops the solver within that interval), renews
/// the lease, and stops the solver when the shutdown grace period is over. The flag answered says
/// whether it was stopped for the shutdown (the job is then handed back, not cancelled).
async fn solver_result(
    ctx: &WorkerContext,
    lease: &queue::Lease,
    mut solver: tokio::task::JoinHandle<SolverResult>,
    flags: &AttemptFlags,
    mut shutdown: watch::Receiver<bool>,
) -> (Result<SolverResult, tokio::task::JoinError>, bool) {
    let heartbeat_every = Duration::from_millis((ctx.config.lease_ms / 3).max(50) as u64);
    let mut heartbeat = tokio::time::interval(heartbeat_every);
    heartbeat.tick().await;
    let mut cancel_poll =
        tokio::time::interval(Duration::from_millis(ctx.config.cancel_poll_ms.max(10)));
    cancel_poll.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut release_at: Option<tokio::time::Instant> = None;
    let mut released = false;
    let result = loop {
        let release_deadline = release_at.filter(|_| !released);
        let release_sleep = async move {
            match release_deadline {
                Some(at) => tokio::time::sleep_until(at).await,
                None => std::future::pending().await,
            }
        };
        tokio::select! {
            result = &mut solver => break result,
            _ = cancel_poll.tick(), if !flags.cancel_requested.load(Ordering::Relaxed) => {
                match store::job_by_id(&ctx.db, &lease.tenant_id, &lease.job_id).await {
                    Ok(Some(job)) if job.cancel_requested => flags.request_cancel(),
                    Ok(_) => {}
                    Err(e) => tracing::warn!(error = format!("{e:#}"), "reading the cancellation flag failed"),
                }
            }
            _ = heartbeat.tick() => match queue::heartbeat(&ctx.db, lease, ctx.config.lease_ms).await {
                Ok(Heartbeat::Held { cancel_requested }) => {
                    if cancel_requested {
                        flags.request_cancel();
                    }
                }
                Ok(Heartbeat::Lost) => {
                    tracing::warn!("lease lost to another worker; abandoning the attempt");
                    flags.lose();
                }
                Err(e) => tracing::warn!(error = format!("{e:#}"), "heartbeat failed"),
            },
            changed = shutdown.changed(), if release_at.is_none() => {
                if changed.is_err() || *shutdown.borrow() {
                    tracing::info!(grace_s = ctx.config.shutdown_grace.as_secs_f64(), "shutting down; letting the job finish");
                    release_at = Some(tokio::time::Instant::now() + ctx.config.shutdown_grace);
                }
            }
            _ = release_sleep => {
                tracing::info!("grace period over; handing the job back to the queue");
                released = true;
                flags.cancel.store(true, Ordering::Relaxed);
            }
        }
    };
    (result, released)
}

/// The outcome of the solver's result: published artifacts, a failure, a cancellation, a
/// hand-back at shutdown or a retry. A run this worker stopped ends by why it was stopped,
/// whichever error the stage that saw the stop answered: a stage's failure raised at the same
/// moment would come again on the next attempt, and a cancelled job is wanted no more.
async fn outcome_of(
    ctx: &WorkerContext,
    lease: &queue::Lease,
    result: Result<SolverResult, tokio::task::JoinError>,
    stopped: Stopped,
) -> Outcome {
    match result {
        Ok(Ok(design)) => {
            record_stage_durations(&design.report.timings_s);
            match publish(ctx, lease, design.artifacts).await {
                Ok(artifacts) => Outcome::Succeeded {
                    artifacts,
                    verification: serde_json::to_string(&api::Verification {
                        verified: design.verification.verified,
                        warning: design.verification.warning,
                    })
                    .ok(),
                },
                Err(e) => Outcome::Retry {
                    code: "storage_error".into(),
                    message: format!("{e:#}"),
                    delay_ms: retry_delay(ctx, lease),
                },
            }
        }
        Ok(Err(_)) if stopped == Stopped::HandBack => Outcome::Release,
        Ok(Err(_)) if stopped == Stopped::Cancel => Outcome::Cancelled,
        // Every stage's cancellation arrives as the one `Cancelled`, whichever stage ran.
        Ok(Err(e)) if e.is_cancelled() => Outcome::Cancelled,
        Ok(Err(e)) => Outcome::Failed {
            code: e.code().to_string(),
            message: e.to_string(),
            report: failure_report(&e),
        },
        Err(join) => {
            tracing::error!(error = %join, "the solver panicked");
            Outcome::Retry {
                code: "internal_error".into(),
                message: "the solver failed unexpectedly".into(),
                delay_ms: retry_delay(ctx, lease),
            }
        }
    }
}

/// The machine-readable figures behind a failure: for an infeasible surface the whole
/// `analysis.json` (scale ratio, where its extremes are, curvature, repair), so an integrator
/// can act on it without parsing the message.
fn failure_report(e: &solver::pipeline::DesignError) -> Option<String> {
    match e {
        solver::pipeline::DesignError::Infeasible(analysis) => {
            String::from_utf8(solver::report::json_bytes(&analysis.report)).ok()
        }
        _ => None,
    }
}

fn retry_delay(ctx: &WorkerContext, lease: &queue::Lease) -> i64 {
    crate::retry::backoff_ms(lease.attempt, ctx.config.retry_base_ms)
}

/// The stored mesh and the solver parameters of a job; an `Err` is the outcome to finish with.
async fn prepared_input(
    ctx: &WorkerContext,
    job: &JobRow,
) -> Result<(Bytes, solver::params::DesignParams), Outcome> {
    let params = crate::params::solver_params(&job.params, ctx.config.faces_max).map_err(|e| {
        Outcome::Failed {
            code: "invalid_parameters".into(),
            message: e.to_string(),
            report: None,
        }
    })?;
    let mesh = ctx
        .storage
        .get(&job.mesh_key)
        .await
        .map_err(|e| Outcome::Retry {
            code: "storage_error".into(),
            message: format!("{e:#}"),
            delay_ms: crate::retry::backoff_ms(job.attempt, ctx.config.retry_base_ms),
        })?;
    Ok((mesh, params))
}

/// Uploads the artifacts under the attempt's own keys and answers their rows; nothing is visible
/// until `finish_attempt` publishes the rows.
async fn publish(
    ctx: &WorkerContext,
    lease: &queue::Lease,
    artifacts: Vec<solver::pipeline::Artifact>,
) -> Result<Vec<ArtifactRow>, storage::StorageError> {
    let mut rows = Vec::with_capacity(artifacts.len());
    for a in artifacts {
        let key = storage::artifact_key(&lease.tenant_id, &lease.job_id, lease.attempt, a.name);
        let sha256 = hex::encode(Sha256::digest(&a.bytes));
        let size_bytes = a.bytes.len() as i64;
        ctx.storage.put(&key, Bytes::from(a.bytes)).await?;
        rows.push(ArtifactRow {
            name: a.name.to_string(),
            attempt: lease.attempt,
            media_type: a.media_type.to_string(),
            size_bytes,
            sha256,
            storage_key: key,
        });
    }
    Ok(rows)
}

async fn finish(ctx: &WorkerContext, lease: &queue::Lease, outcome: Outcome) {
    let counter = match &outcome {
        Outcome::Succeeded { .. } => metrics::ATTEMPTS_SUCCEEDED,
        Outcome::Failed { .. } => metrics::ATTEMPTS_FAILED,
        Outcome::Cancelled => metrics::ATTEMPTS_CANCELLED,
        Outcome::Retry { .. } | Outcome::Release => metrics::ATTEMPTS_RETRIED,
    };
    match queue::finish_attempt(&ctx.db, lease, &outcome).await {
        Ok(true) => {
            metrics::count(counter);
            tracing::info!(outcome = outcome_name(&outcome), "attempt finished");
            ctx.hub.wake(Wake::Job(lease.job_id.clone()));
            if matches!(outcome, Outcome::Retry { .. } | Outcome::Release) {
                ctx.hub.wake(Wake::Queued);
            }
        }
        Ok(false) => {
            metrics::count(metrics::ATTEMPTS_LOST);
            tracing::warn!("the attempt was stale at completion; its results are discarded");
        }
        // The lease runs out and another worker re-runs the job: nothing is lost.
        Err(e) => tracing::error!(error = format!("{e:#}"), "finishing the attempt failed"),
    }
}

fn outcome_name(outcome: &Outcome) -> &'static str {
    match outcome {
        Outcome::Succeeded { .. } => "succeeded",
        Outcome::Failed { .. } => "failed",
        Outcome::Cancelled => "cancelled",
        Outcome::Retry { .. } => "retry",
        Outcome::Release => "released",
    }
}
