//! One behavioural suite for the queue and the job store, run against SQLite and PostgreSQL.
//!
//! Lease expiry is exercised without sleeping: a claim with a negative lease duration starts an
//! attempt whose lease has already run out, exactly what a dead worker leaves behind.

use std::collections::BTreeSet;

use server::db::Db;
use server::queue::{self, CancelResult, Heartbeat, Outcome};
use server::store::{self, ArtifactRow, IdempotencyClaim, NewJob};

const LEASE_MS: i64 = 60_000;
const EXPIRED_MS: i64 = -1_000;

async fn tenant(db: &Db, name: &str) -> String {
    store::ensure_tenant(db, name).await.unwrap().id
}

async fn new_job(db: &Db, tenant_id: &str, attempts_max: i64) -> String {
    let id = uuid::Uuid::now_v7().to_string();
    let job = NewJob {
        id: id.clone(),
        tenant_id: tenant_id.to_string(),
        params: "{}".into(),
        mesh_key: format!("tenants/{tenant_id}/jobs/{id}/input/mesh"),
        mesh_file_name: Some("dome.obj".into()),
        mesh_size: 10,
        mesh_sha256: "00".into(),
        mesh_vertices: 3,
        mesh_faces: 1,
        webhook_url: None,
        attempts_max,
    };
    store::insert_job(db, &job, None).await.unwrap();
    id
}

async fn status_of(db: &Db, tenant_id: &str, id: &str) -> String {
    store::job_by_id(db, tenant_id, id)
        .await
        .unwrap()
        .unwrap()
        .status
}

fn artifact(name: &str, attempt: i64) -> ArtifactRow {
    ArtifactRow {
        name: name.into(),
        attempt,
        media_type: "application/json".into(),
        size_bytes: 2,
        sha256: format!("sha-{attempt}"),
        storage_key: format!("attempts/{attempt}/{name}"),
    }
}

async fn claim_is_exclusive_and_starts_attempt_one(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let first = queue::claim_next_job(&db, "w1", LEASE_MS)
        .await
        .unwrap()
        .expect("a queued job is claimable");
    assert_eq!(first.job.id, id);
    assert_eq!(first.lease.attempt, 1);
    assert!(
        queue::claim_next_job(&db, "w2", LEASE_MS)
            .await
            .unwrap()
            .is_none(),
        "a leased job is not claimable"
    );
    assert_eq!(status_of(&db, &t, &id).await, "running");
}

async fn concurrent_claimers_never_share_an_attempt(db: Db) {
    let t = tenant(&db, "a").await;
    let mut ids = BTreeSet::new();
    for _ in 0..24 {
        ids.insert(new_job(&db, &t, 3).await);
    }
    let mut tasks = Vec::new();
    for w in 0..6 {
        let db = db.clone();
        tasks.push(tokio::spawn(async move {
            let mut mine = Vec::new();
            while let Some(c) = queue::claim_next_job(&db, &format!("w{w}"), LEASE_MS)
                .await
                .unwrap()
            {
                mine.push((c.job.id.clone(), c.lease.attempt));
            }
            mine
        }));
    }
    let mut claimed = Vec::new();
    for t in tasks {
        claimed.extend(t.await.unwrap());
    }
    let unique: BTreeSet<_> = claimed.iter().cloned().collect();
    assert_eq!(
        unique.len(),
        claimed.len(),
        "an attempt was claimed twice: {claimed:?}"
    );
    assert_eq!(
        claimed
            .iter()
            .map(|(id, _)| id.clone())
            .collect::<BTreeSet<_>>(),
        ids,
        "every job is claimed exactly once"
    );
    assert!(claimed.iter().all(|(_, a)| *a == 1));
}

async fn expired_lease_is_reclaimed_and_the_stale_attempt_is_fenced(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let dead = queue::claim_next_job(&db, "dead", EXPIRED_MS)
        .await
        .unwrap()
        .unwrap();
    let live = queue::claim_next_job(&db, "live", LEASE_MS)
        .await
        .unwrap()
        .expect("an expired lease is reclaimed");
    assert_eq!(live.job.id, id);
    assert_eq!(live.lease.attempt, 2);

    // The stale attempt can neither renew, report progress, nor complete or publish artifacts.
    assert_eq!(
        queue::heartbeat(&db, &dead.lease, LEASE_MS).await.unwrap(),
        Heartbeat::Lost
    );
    let progress = api::Progress {
        stage: "flatten".into(),
        fraction: 0.5,
        iteration: Some(3),
        residual: Some(0.1),
    };
    assert_eq!(
        queue::append_progress(&db, &dead.lease, &progress)
            .await
            .unwrap(),
        None
    );
    let stale = Outcome::Succeeded {
        artifacts: vec![artifact("report.json", 1)],
    };
    assert!(
        !queue::finish_attempt(&db, &dead.lease, &stale)
            .await
            .unwrap()
    );
    assert!(store::artifacts_of(&db, &id).await.unwrap().is_empty());

    assert_eq!(
        queue::heartbeat(&db, &live.lease, LEASE_MS).await.unwrap(),
        Heartbeat::Held {
            cancel_requested: false
        }
    );
    assert!(
        queue::append_progress(&db, &live.lease, &progress)
            .await
            .unwrap()
            .is_some()
    );
    let done = Outcome::Succeeded {
        artifacts: vec![artifact("report.json", 2), artifact("pattern.svg", 2)],
    };
    assert!(
        queue::finish_attempt(&db, &live.lease, &done)
            .await
            .unwrap()
    );
    assert!(
        !queue::finish_attempt(&db, &dead.lease, &stale)
            .await
            .unwrap(),
        "a stale attempt cannot overwrite a finished job"
    );

    let published = store::artifacts_of(&db, &id).await.unwrap();
    assert_eq!(published.len(), 2);
    assert!(
        published.iter().all(|a| a.attempt == 2),
        "exactly one attempt's artifacts are visible: {published:?}"
    );
    assert_eq!(status_of(&db, &t, &id).await, "succeeded");
    assert!(
        queue::claim_next_job(&db, "w", LEASE_MS)
            .await
            .unwrap()
            .is_none(),
        "a finished job is never claimed again"
    );
}

async fn event_log_has_contiguous_sequence_and_attempts(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let c = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    for i in 0..5 {
        let p = api::Progress {
            stage: "optimize_3d".into(),
            fraction: i as f64 / 5.0,
            iteration: Some(i),
            residual: None,
        };
        queue::append_progress(&db, &c.lease, &p)
            .await
            .unwrap()
            .unwrap();
    }
    assert!(
        queue::finish_attempt(&db, &c.lease, &Outcome::Succeeded { artifacts: vec![] })
            .await
            .unwrap()
    );
    let events = store::events_after(&db, &id, 0, 100).await.unwrap();
    let seqs: Vec<i64> = events.iter().map(|e| e.seq).collect();
    assert_eq!(
        seqs,
        (1..=8).collect::<Vec<_>>(),
        "queued, running, five progress events, succeeded"
    );
    assert_eq!(events.first().unwrap().kind, "status");
    assert_eq!(events.last().unwrap().kind, "status");
    let resumed = store::events_after(&db, &id, 3, 100).await.unwrap();
    assert_eq!(
        resumed.first().unwrap().seq,
        4,
        "resuming after an id gives the next event, no duplicates"
    );
    let last: api::StatusEvent = serde_json::from_str(&events.last().unwrap().data).unwrap();
    assert_eq!(last.status, api::JobStatus::Succeeded);
}

async fn transient_failures_retry_with_backoff_up_to_the_cap(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 2).await;
    let c1 = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    let later = Outcome::Retry {
        code: "storage_error".into(),
        message: "down".into(),
        delay_ms: 60_000,
    };
    assert!(queue::finish_attempt(&db, &c1.lease, &later).await.unwrap());
    assert_eq!(status_of(&db, &t, &id).await, "queued");
    assert!(
        queue::claim_next_job(&db, "w", LEASE_MS)
            .await
            .unwrap()
            .is_none(),
        "not before the backoff has passed"
    );

    // Make it due now, as if the backoff had passed.
    sqlx::query("UPDATE jobs SET run_after = 0 WHERE id = $1")
        .bind(&id)
        .execute(&db.pool)
        .await
        .unwrap();
    let c2 = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(c2.lease.attempt, 2);
    assert!(queue::finish_attempt(&db, &c2.lease, &later).await.unwrap());
    let row = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(row.status, "failed", "the cap of two attempts is reached");
    assert_eq!(row.error_code.as_deref(), Some("storage_error"));
    assert!(queue::backoff_ms(2, 100) > queue::backoff_ms(1, 100));
}

async fn bad_input_fails_at_once_without_retry(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 5).await;
    let c = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    let failed = Outcome::Failed {
        code: "infeasible_surface".into(),
        message: "scale ratio 2.4".into(),
        report: Some(r#"{"scale_ratio":2.4}"#.into()),
    };
    assert!(queue::finish_attempt(&db, &c.lease, &failed).await.unwrap());
    let row = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(row.status, "failed");
    assert_eq!(row.error_code.as_deref(), Some("infeasible_surface"));
    let view = server::views::job_view(&row, &[]);
    assert_eq!(view.error.unwrap().report.unwrap()["scale_ratio"], 2.4);
    assert!(
        queue::claim_next_job(&db, "w", LEASE_MS)
            .await
            .unwrap()
            .is_none()
    );
}

async fn cancellation_of_queued_and_running_jobs(db: Db) {
    let t = tenant(&db, "a").await;
    let running = new_job(&db, &t, 3).await;
    let c = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    let queued = new_job(&db, &t, 3).await;

    assert_eq!(
        queue::cancel_job(&db, &t, &queued).await.unwrap(),
        CancelResult::Cancelled
    );
    assert_eq!(status_of(&db, &t, &queued).await, "cancelled");
    assert!(
        queue::claim_next_job(&db, "w2", LEASE_MS)
            .await
            .unwrap()
            .is_none(),
        "a cancelled job is never claimed"
    );

    assert_eq!(
        queue::cancel_job(&db, &t, &running).await.unwrap(),
        CancelResult::Requested
    );
    assert_eq!(
        queue::heartbeat(&db, &c.lease, LEASE_MS).await.unwrap(),
        Heartbeat::Held {
            cancel_requested: true
        }
    );
    assert!(
        queue::finish_attempt(&db, &c.lease, &Outcome::Cancelled)
            .await
            .unwrap()
    );
    assert_eq!(status_of(&db, &t, &running).await, "cancelled");
    assert_eq!(
        queue::cancel_job(&db, &t, &running).await.unwrap(),
        CancelResult::AlreadyTerminal
    );
}

async fn released_jobs_run_again_without_losing_an_attempt(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 1).await;
    let c = queue::claim_next_job(&db, "w", LEASE_MS)
        .await
        .unwrap()
        .unwrap();
    assert!(
        queue::finish_attempt(&db, &c.lease, &Outcome::Release)
            .await
            .unwrap()
    );
    assert_eq!(status_of(&db, &t, &id).await, "queued");
    let again = queue::claim_next_job(&db, "w2", LEASE_MS)
        .await
        .unwrap()
        .expect("a released job is claimable at once");
    assert_eq!(again.lease.attempt, 2);
    let retry = Outcome::Retry {
        code: "x".into(),
        message: "y".into(),
        delay_ms: 0,
    };
    assert!(
        queue::finish_attempt(&db, &again.lease, &retry)
            .await
            .unwrap()
    );
    assert_eq!(
        status_of(&db, &t, &id).await,
        "failed",
        "the release did not count, the retry did"
    );
}

async fn dead_worker_without_attempts_left_is_reaped(db: Db) {
    let t = tenant(&db, "a").await;
    let exhausted = new_job(&db, &t, 1).await;
    queue::claim_next_job(&db, "dead", EXPIRED_MS)
        .await
        .unwrap()
        .unwrap();
    assert!(
        queue::claim_next_job(&db, "w", LEASE_MS)
            .await
            .unwrap()
            .is_none(),
        "no attempts left"
    );
    assert_eq!(queue::reap_expired_jobs(&db).await.unwrap(), 1);
    let row = store::job_by_id(&db, &t, &exhausted)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(row.status, "failed");
    assert_eq!(row.error_code.as_deref(), Some("worker_lost"));
}

async fn jobs_are_tenant_scoped(db: Db) {
    let a = tenant(&db, "a").await;
    let b = tenant(&db, "b").await;
    let id = new_job(&db, &a, 3).await;
    assert!(store::job_by_id(&db, &b, &id).await.unwrap().is_none());
    assert!(
        store::list_jobs(&db, &b, None, None, 10)
            .await
            .unwrap()
            .is_empty()
    );
    assert_eq!(
        queue::cancel_job(&db, &b, &id).await.unwrap(),
        CancelResult::NotFound
    );
    assert_eq!(store::delete_job(&db, &b, &id).await.unwrap(), Some(vec![]));
    assert!(
        store::job_by_id(&db, &a, &id).await.unwrap().is_some(),
        "another tenant cannot delete it"
    );
}

async fn listing_pages_newest_first(db: Db) {
    let t = tenant(&db, "a").await;
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(new_job(&db, &t, 3).await);
    }
    let mut seen = Vec::new();
    let mut cursor = None;
    loop {
        let page = store::list_jobs(&db, &t, Some("queued"), cursor.clone(), 2)
            .await
            .unwrap();
        if page.is_empty() {
            break;
        }
        cursor = page.last().map(|r| (r.created_at, r.id.clone()));
        seen.extend(page.into_iter().map(|r| r.id));
    }
    ids.reverse();
    assert_eq!(seen, ids);
}

async fn idempotency_keys_distinguish_bodies_and_in_flight_requests(db: Db) {
    let t = tenant(&db, "a").await;
    assert_eq!(
        store::claim_idempotency_key(&db, &t, "k", "h1")
            .await
            .unwrap(),
        IdempotencyClaim::Reserved
    );
    assert_eq!(
        store::claim_idempotency_key(&db, &t, "k", "h1")
            .await
            .unwrap(),
        IdempotencyClaim::InFlight
    );
    assert_eq!(
        store::claim_idempotency_key(&db, &t, "k", "h2")
            .await
            .unwrap(),
        IdempotencyClaim::Mismatch
    );
    let id = uuid::Uuid::now_v7().to_string();
    let job = NewJob {
        id: id.clone(),
        tenant_id: t.clone(),
        params: "{}".into(),
        mesh_key: "m".into(),
        mesh_file_name: None,
        mesh_size: 1,
        mesh_sha256: "00".into(),
        mesh_vertices: 0,
        mesh_faces: 0,
        webhook_url: None,
        attempts_max: 1,
    };
    store::insert_job(&db, &job, Some("k")).await.unwrap();
    assert_eq!(
        store::claim_idempotency_key(&db, &t, "k", "h1")
            .await
            .unwrap(),
        IdempotencyClaim::Existing(id)
    );
    let other = tenant(&db, "b").await;
    assert_eq!(
        store::claim_idempotency_key(&db, &other, "k", "h2")
            .await
            .unwrap(),
        IdempotencyClaim::Reserved,
        "keys are per tenant"
    );
}

/// Runs each behaviour against both backends.
macro_rules! both_backends {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                let (db, _dir) = crate::common::sqlite_db().await;
                super::$name(db).await;
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                if let Some(db) = crate::common::postgres_db().await {
                    super::$name(db).await;
                }
            }
        }
    )*};
}

both_backends!(
    claim_is_exclusive_and_starts_attempt_one,
    concurrent_claimers_never_share_an_attempt,
    expired_lease_is_reclaimed_and_the_stale_attempt_is_fenced,
    event_log_has_contiguous_sequence_and_attempts,
    transient_failures_retry_with_backoff_up_to_the_cap,
    bad_input_fails_at_once_without_retry,
    cancellation_of_queued_and_running_jobs,
    released_jobs_run_again_without_losing_an_attempt,
    dead_worker_without_attempts_left_is_reaped,
    jobs_are_tenant_scoped,
    listing_pages_newest_first,
    idempotency_keys_distinguish_bodies_and_in_flight_requests,
);
