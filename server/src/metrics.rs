//! Process counters and their Prometheus text exposition.
//!
//! Hand-written: a few atomic counters and one text format; a metrics crate would add a
//! registry and a dependency tree for what is thirty lines here.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering};

/// Counters of one process.
#[derive(Debug, Default)]
pub struct Metrics {
    pub http_requests_2xx: AtomicU64,
    pub http_requests_3xx: AtomicU64,
    pub http_requests_4xx: AtomicU64,
    pub http_requests_5xx: AtomicU64,
    pub jobs_submitted: AtomicU64,
    pub jobs_rejected: AtomicU64,
    pub attempts_started: AtomicU64,
    pub attempts_succeeded: AtomicU64,
    pub attempts_failed: AtomicU64,
    pub attempts_cancelled: AtomicU64,
    pub attempts_retried: AtomicU64,
    pub attempts_lost: AtomicU64,
    pub progress_events: AtomicU64,
}

impl Metrics {
    pub fn count_status(&self, status: u16) {
        let counter = match status {
            200..=299 => &self.http_requests_2xx,
            300..=399 => &self.http_requests_3xx,
            400..=499 => &self.http_requests_4xx,
            _ => &self.http_requests_5xx,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }

    /// The Prometheus text format (version 0.0.4) of the counters and the given job gauges.
    pub fn render(&self, job_counts: &[(api::JobStatus, i64)]) -> String {
        let mut out = String::new();
        let get = |c: &AtomicU64| c.load(Ordering::Relaxed);
        let _ = writeln!(
            out,
            "# HELP auxetic_http_requests_total HTTP responses by status class."
        );
        let _ = writeln!(out, "# TYPE auxetic_http_requests_total counter");
        for (class, c) in [
            ("2xx", &self.http_requests_2xx),
            ("3xx", &self.http_requests_3xx),
            ("4xx", &self.http_requests_4xx),
            ("5xx", &self.http_requests_5xx),
        ] {
            let _ = writeln!(
                out,
                "auxetic_http_requests_total{{class=\"{class}\"}} {}",
                get(c)
            );
        }
        for (name, help, c) in [
            (
                "auxetic_jobs_submitted_total",
                "Jobs accepted into the queue by this process.",
                &self.jobs_submitted,
            ),
            (
                "auxetic_jobs_rejected_total",
                "Submissions rejected before queuing (bad input, limits).",
                &self.jobs_rejected,
            ),
            (
                "auxetic_attempts_started_total",
                "Attempts claimed by this process's workers.",
                &self.attempts_started,
            ),
            (
                "auxetic_attempts_succeeded_total",
                "Attempts that published their artifacts.",
                &self.attempts_succeeded,
            ),
            (
                "auxetic_attempts_failed_total",
                "Attempts that ended the job as failed.",
                &self.attempts_failed,
            ),
            (
                "auxetic_attempts_cancelled_total",
                "Attempts stopped by cancellation.",
                &self.attempts_cancelled,
            ),
            (
                "auxetic_attempts_retried_total",
                "Attempts that failed transiently and were queued again or released.",
                &self.attempts_retried,
            ),
            (
                "auxetic_attempts_lost_total",
                "Attempts whose lease was lost to another worker.",
                &self.attempts_lost,
            ),
            (
                "auxetic_progress_events_total",
                "Progress events written by this process's workers.",
                &self.progress_events,
            ),
        ] {
            let _ = writeln!(out, "# HELP {name} {help}");
            let _ = writeln!(out, "# TYPE {name} counter");
            let _ = writeln!(out, "{name} {}", get(c));
        }
        let _ = writeln!(out, "# HELP auxetic_jobs Jobs in the database by status.");
        let _ = writeln!(out, "# TYPE auxetic_jobs gauge");
        for status in api::JobStatus::ALL {
            let n = job_counts
                .iter()
                .find(|(s, _)| *s == status)
                .map_or(0, |(_, n)| *n);
            let _ = writeln!(out, "auxetic_jobs{{status=\"{}\"}} {n}", status.name());
        }
        out
    }
}
