//! Process metrics through the `metrics` facade, exposed in the Prometheus text format by `metrics-exporter-prometheus` on a listener of their own.
//!
//! `/metrics` counts every tenant together, so it is not on the API's listener, where any
//! caller could read it: `--metrics-addr` gives it an address of its own, meant for the
//! operators' network. Without that flag no recorder is installed and every metric call is a
//! no-op, so that nothing accumulates unread. Gauges of the database (jobs by status, queue
//! depth) are read at each scrape.

use std::sync::OnceLock;
use std::time::Duration;

use axum::Router;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{HeaderValue, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use crate::db::Db;

/// HTTP responses by status class (2xx, 3xx, 4xx, 5xx).
pub const HTTP_REQUESTS: &str = "auxetic_http_requests_total";
/// Time to the response head, by method, route template and status.
pub const HTTP_REQUEST_DURATION: &str = "auxetic_http_request_duration_seconds";
pub const JOBS_SUBMITTED: &str = "auxetic_jobs_submitted_total";
pub const JOBS_REJECTED: &str = "auxetic_jobs_rejected_total";
pub const ATTEMPTS_STARTED: &str = "auxetic_attempts_started_total";
pub const ATTEMPTS_SUCCEEDED: &str = "auxetic_attempts_succeeded_total";
pub const ATTEMPTS_FAILED: &str = "auxetic_attempts_failed_total";
pub const ATTEMPTS_CANCELLED: &str = "auxetic_attempts_cancelled_total";
pub const ATTEMPTS_RETRIED: &str = "auxetic_attempts_retried_total";
pub const ATTEMPTS_LOST: &str = "auxetic_attempts_lost_total";
pub const PROGRESS_EVENTS: &str = "auxetic_progress_events_total";
/// Wall time of one pipeline stage of one attempt, by stage.
pub const STAGE_DURATION: &str = "auxetic_job_stage_duration_seconds";
/// Wall time of one attempt from its claim to its end, by outcome.
pub const ATTEMPT_DURATION: &str = "auxetic_attempt_duration_seconds";
/// Jobs waiting for a worker (queued), over all tenants.
pub const QUEUE_DEPTH: &str = "auxetic_queue_depth";
/// Jobs in the database by status, over all tenants.
pub const JOBS: &str = "auxetic_jobs";

/// Histogram buckets in seconds: requests take milliseconds, stages and attempts up to minutes.
const BUCKETS_S: [f64; 16] = [
    0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0,
];

static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();

/// Why the metrics listener could not start.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("cannot install the metrics recorder")]
    Recorder(#[from] metrics_exporter_prometheus::BuildError),
    #[error("cannot listen for metrics on {addr}")]
    Listen {
        addr: String,
        #[source]
        source: std::io::Error,
    },
}

/// Installs the process-wide recorder once (with histogram buckets and every metric's help
/// text) and answers its handle.
fn handle() -> Result<&'static PrometheusHandle, MetricsError> {
    if let Some(h) = HANDLE.get() {
        return Ok(h);
    }
    let installed = PrometheusBuilder::new()
        .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), &BUCKETS_S)?
        .install_recorder()?;
    describe();
    Ok(HANDLE.get_or_init(|| installed))
}

fn describe() {
    use metrics::{describe_counter, describe_gauge, describe_histogram};
    describe_counter!(HTTP_REQUESTS, "HTTP responses by status class.");
    describe_histogram!(
        HTTP_REQUEST_DURATION,
        metrics::Unit::Seconds,
        "Time to the response head, by method, route and status."
    );
    describe_counter!(
        JOBS_SUBMITTED,
        "Jobs accepted into the queue by this process."
    );
    describe_counter!(
        JOBS_REJECTED,
        "Submissions rejected before queuing (bad input, limits)."
    );
    describe_counter!(
        ATTEMPTS_STARTED,
        "Attempts claimed by this process's workers."
    );
    describe_counter!(
        ATTEMPTS_SUCCEEDED,
        "Attempts that published their artifacts."
    );
    describe_counter!(ATTEMPTS_FAILED, "Attempts that ended the job as failed.");
    describe_counter!(ATTEMPTS_CANCELLED, "Attempts stopped by cancellation.");
    describe_counter!(
        ATTEMPTS_RETRIED,
        "Attempts that failed transiently and were queued again or released."
    );
    describe_counter!(
        ATTEMPTS_LOST,
        "Attempts whose lease was lost to another worker."
    );
    describe_counter!(
        PROGRESS_EVENTS,
        "Progress events written by this process's workers."
    );
    describe_histogram!(
        STAGE_DURATION,
        metrics::Unit::Seconds,
        "Wall time of one pipeline stage of one attempt, by stage."
    );
    describe_histogram!(
        ATTEMPT_DURATION,
        metrics::Unit::Seconds,
        "Wall time of one attempt from its claim to its end, by outcome."
    );
    describe_gauge!(
        QUEUE_DEPTH,
        "Jobs queued for a worker, over all tenants (read at scrape)."
    );
    describe_gauge!(
        JOBS,
        "Jobs in the database by status, over all tenants (read at scrape)."
    );
}

/// Adds one to a counter without labels.
pub fn count(name: &'static str) {
    metrics::counter!(name).increment(1);
}

/// The status class label of an HTTP status: `2xx` ... `5xx`.
fn status_class(status: u16) -> &'static str {
    match status {
        200..=299 => "2xx",
        300..=399 => "3xx",
        400..=499 => "4xx",
        _ => "5xx",
    }
}

/// Counts a response by its status class.
pub fn count_response(status: u16) {
    metrics::counter!(HTTP_REQUESTS, "class" => status_class(status)).increment(1);
}

/// Middleware of the routed endpoints: records each request's time to its response head by
/// method, route template (`/v1/jobs/{id}`, never the id itself, to keep the label set small)
/// and status.
pub async fn observe_request(request: Request, next: Next) -> Response {
    let started = std::time::Instant::now();
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = request.method().as_str().to_string();
    let response = next.run(request).await;
    metrics::histogram!(
        HTTP_REQUEST_DURATION,
        "method" => method,
        "route" => route,
        "status" => response.status().as_str().to_string()
    )
    .record(started.elapsed().as_secs_f64());
    response
}

/// Binds `addr` and serves `GET /metrics` there until `shutdown`; prints
/// `auxetic: metrics on http://ADDR` (the bound address, for port 0). Installs the recorder.
pub async fn spawn_listener(
    addr: &str,
    db: Db,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) -> Result<tokio::task::JoinHandle<()>, MetricsError> {
    let handle = handle()?;
    let listen = |source| MetricsError::Listen {
        addr: addr.to_string(),
        source,
    };
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(listen)?;
    let local = listener.local_addr().map_err(listen)?;
    tracing::info!(address = %local, "metrics listening");
    eprintln!("auxetic: metrics on http://{local}");
    // Histograms keep raw samples until upkeep folds them into buckets.
    tokio::spawn(async move {
        let mut every = tokio::time::interval(Duration::from_secs(5));
        loop {
            every.tick().await;
            handle.run_upkeep();
        }
    });
    let app = Router::new().route("/metrics", get(scrape)).with_state(db);
    Ok(tokio::spawn(async move {
        let stopped = async move {
            let _ = shutdown.wait_for(|v| *v).await;
        };
        if let Err(e) = axum::serve(listener, app)
            .with_graceful_shutdown(stopped)
            .await
        {
            tracing::warn!(error = %e, "the metrics listener failed");
        }
    }))
}

/// `GET /metrics`: the database gauges read now, then every metric in the text format.
async fn scrape(State(db): State<Db>) -> Response {
    match crate::store::job_counts(&db).await {
        Ok(counts) => {
            for status in api::JobStatus::ALL {
                let n = counts
                    .iter()
                    .find(|(s, _)| *s == status)
                    .map_or(0, |(_, n)| *n);
                metrics::gauge!(JOBS, "status" => status.name()).set(n as f64);
                if status == api::JobStatus::Queued {
                    metrics::gauge!(QUEUE_DEPTH).set(n as f64);
                }
            }
        }
        Err(e) => tracing::warn!(
            error = format!("{e:#}"),
            "reading job counts for metrics failed"
        ),
    }
    let body = HANDLE.get().map(|h| h.render()).unwrap_or_default();
    let mut r = body.into_response();
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
    );
    r
}
