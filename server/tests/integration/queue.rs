//! One behavioural suite for the queue and the job store, run against SQLite and PostgreSQL.
//!
//! Lease expiry is exercised without sleeping: a claim with a negative lease duration starts an
//! attempt whose lease has already run out, exactly what a dead worker leaves behind.

use std::collections::BTreeSet;

use api::JobStatus;
use server::db::Db;
use server::queue::{self, CancelResult, Heartbeat, Outcome};
use server::store::{self, ArtifactRow, IdempotencyKey, KeyBinding, NewJob, StoreError, Submitted};

const LEASE_MS: i64 = 60_000;
const EXPIRED_MS: i64 = -1_000;

async fn tenant(db: &Db, name: &str) -> String {
    store::ensure_tenant(db, name).await.unwrap().id
}

fn job_of(tenant_id: &str, attempts_max: i64) -> NewJob {
    let id = uuid::Uuid::now_v7().to_string();
    NewJob {
        id: id.clone(),
        tenant_id: tenant_id.to_string(),
        params: "{}".into(),
        input_kind: server::store::InputKind::Mesh,
        mesh_key: format!("tenants/{tenant_id}/jobs/{id}/input/mesh"),
        mesh_file_name: Some("dome.obj".into()),
        mesh_size: 10,
        mesh_sha256: "00".into(),
        mesh_vertices: 3,
        mesh_faces: 1,
        webhook_url: None,
        attempts_max,
    }
}

async fn new_job(db: &Db, tenant_id: &str, attempts_max: i64) -> String {
    let job = job_of(tenant_id, attempts_max);
    match store::submit_job(db, &job, None, i64::MAX).await.unwrap() {
        Submitted::Queued(row) => assert_eq!(row.id.to_string(), job.id),
        other => panic!("not queued: {other:?}"),
    }
    job.id
}

async fn status_of(db: &Db, tenant_id: &str, id: &str) -> JobStatus {
    store::job_by_id(db, tenant_id, id)
        .await
        .unwrap()
        .unwrap()
        .status
}

/// The job `worker` claims next, if any is claimable.
async fn claimed(db: &Db, worker: &str, lease_ms: i64) -> Option<queue::Claim> {
    queue::claim_next_job(db, worker, lease_ms).await.unwrap()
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
    let first = claimed(&db, "w1", LEASE_MS)
        .await
        .expect("a queued job is claimable");
    assert_eq!(first.job.id.to_string(), id);
    assert_eq!(first.lease.attempt, 1);
    assert!(
        claimed(&db, "w2", LEASE_MS).await.is_none(),
        "a leased job is not claimable"
    );
    assert_eq!(status_of(&db, &t, &id).await, JobStatus::Running);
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
            while let Some(c) = claimed(&db, &format!("w{w}"), LEASE_MS).await {
                mine.push((c.job.id.to_string(), c.lease.attempt));
            }
            mine
        }));
    }
    let mut claims = Vec::new();
    for t in tasks {
        claims.extend(t.await.unwrap());
    }
    let unique: BTreeSet<_> = claims.iter().cloned().collect();
    assert_eq!(
        unique.len(),
        claims.len(),
        "an attempt was claimed twice: {claims:?}"
    );
    assert_eq!(
        claims
            .iter()
            .map(|(id, _)| id.clone())
            .collect::<BTreeSet<_>>(),
        ids,
        "every job is claimed exactly once"
    );
    assert!(claims.iter().all(|(_, a)| *a == 1));
}

async fn expired_lease_is_reclaimed_and_the_stale_attempt_is_fenced(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let dead = claimed(&db, "dead", EXPIRED_MS).await.unwrap();
    let live = claimed(&db, "live", LEASE_MS)
        .await
        .expect("an expired lease is reclaimed");
    assert_eq!(live.job.id.to_string(), id);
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
        verification: None,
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
    let verification = api::Verification {
        verified: false,
        warning: Some("NOT VERIFIED: no equilibrium".into()),
    };
    let done = Outcome::Succeeded {
        artifacts: vec![artifact("report.json", 2), artifact("pattern.svg", 2)],
        verification: serde_json::to_string(&verification).ok(),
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
    assert_eq!(status_of(&db, &t, &id).await, JobStatus::Succeeded);
    // The job's status view says what the deployment check proved.
    let row = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    let view = server::views::job_view(&row, &published);
    assert_eq!(view.verification, Some(verification));
    assert!(
        claimed(&db, "w", LEASE_MS).await.is_none(),
        "a finished job is never claimed again"
    );
}

async fn event_log_has_contiguous_sequence_and_attempts(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let c = claimed(&db, "w", LEASE_MS).await.unwrap();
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
        queue::finish_attempt(
            &db,
            &c.lease,
            &Outcome::Succeeded {
                artifacts: vec![],
                verification: None,
            }
        )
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
    let c1 = claimed(&db, "w", LEASE_MS).await.unwrap();
    let later = Outcome::Retry {
        code: "storage_error".into(),
        message: "down".into(),
        delay_ms: 60_000,
    };
    assert!(queue::finish_attempt(&db, &c1.lease, &later).await.unwrap());
    assert_eq!(status_of(&db, &t, &id).await, JobStatus::Queued);
    assert!(
        claimed(&db, "w", LEASE_MS).await.is_none(),
        "not before the backoff has passed"
    );

    // Make it due now, as if the backoff had passed.
    sqlx::query("UPDATE jobs SET run_after = 0 WHERE id = $1")
        .bind(&id)
        .execute(&db.pool)
        .await
        .unwrap();
    let c2 = claimed(&db, "w", LEASE_MS).await.unwrap();
    assert_eq!(c2.lease.attempt, 2);
    assert!(queue::finish_attempt(&db, &c2.lease, &later).await.unwrap());
    let row = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(
        row.status,
        JobStatus::Failed,
        "the cap of two attempts is reached"
    );
    assert_eq!(row.error_code.as_deref(), Some("storage_error"));
    assert!(server::retry::backoff_ms(2, 100) > server::retry::backoff_ms(1, 100));
}

async fn bad_input_fails_at_once_without_retry(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 5).await;
    let c = claimed(&db, "w", LEASE_MS).await.unwrap();
    let failed = Outcome::Failed {
        code: "infeasible_surface".into(),
        message: "scale ratio 2.4".into(),
        report: Some(r#"{"scale_ratio":2.4}"#.into()),
    };
    assert!(queue::finish_attempt(&db, &c.lease, &failed).await.unwrap());
    let row = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(row.status, JobStatus::Failed);
    assert_eq!(row.error_code.as_deref(), Some("infeasible_surface"));
    let view = server::views::job_view(&row, &[]);
    assert_eq!(view.error.unwrap().report.unwrap()["scale_ratio"], 2.4);
    assert!(claimed(&db, "w", LEASE_MS).await.is_none());
}

async fn cancellation_of_queued_and_running_jobs(db: Db) {
    let t = tenant(&db, "a").await;
    let running = new_job(&db, &t, 3).await;
    let c = claimed(&db, "w", LEASE_MS).await.unwrap();
    let queued = new_job(&db, &t, 3).await;

    assert_eq!(
        queue::cancel_job(&db, &t, &queued).await.unwrap(),
        CancelResult::Cancelled
    );
    assert_eq!(status_of(&db, &t, &queued).await, JobStatus::Cancelled);
    assert!(
        claimed(&db, "w2", LEASE_MS).await.is_none(),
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
    assert_eq!(status_of(&db, &t, &running).await, JobStatus::Cancelled);
    assert_eq!(
        queue::cancel_job(&db, &t, &running).await.unwrap(),
        CancelResult::AlreadyTerminal
    );
}

async fn released_jobs_run_again_without_losing_an_attempt(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 1).await;
    let c = claimed(&db, "w", LEASE_MS).await.unwrap();
    assert!(
        queue::finish_attempt(&db, &c.lease, &Outcome::Release)
            .await
            .unwrap()
    );
    assert_eq!(status_of(&db, &t, &id).await, JobStatus::Queued);
    let again = claimed(&db, "w2", LEASE_MS)
        .await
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
        JobStatus::Failed,
        "the release did not count, the retry did"
    );
}

async fn dead_worker_without_attempts_left_is_reaped(db: Db) {
    let t = tenant(&db, "a").await;
    let exhausted = new_job(&db, &t, 1).await;
    claimed(&db, "dead", EXPIRED_MS).await.unwrap();
    assert!(
        claimed(&db, "w", LEASE_MS).await.is_none(),
        "no attempts left"
    );
    assert_eq!(queue::reap_expired_jobs(&db).await.unwrap(), 1);
    let row = store::job_by_id(&db, &t, &exhausted)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(row.status, JobStatus::Failed);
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
        let page = store::list_jobs(&db, &t, Some(JobStatus::Queued), cursor.clone(), 2)
            .await
            .unwrap();
        if page.is_empty() {
            break;
        }
        cursor = page.last().map(|(r, _)| (r.created_at, r.id.to_string()));
        seen.extend(page.into_iter().map(|(r, _)| r.id.to_string()));
    }
    ids.reverse();
    assert_eq!(seen, ids);
}

fn key<'a>(key: &'a str, request_sha256: &'a str) -> IdempotencyKey<'a> {
    IdempotencyKey {
        key,
        request_sha256,
    }
}

async fn idempotency_keys_bind_one_job_per_request(db: Db) {
    let t = tenant(&db, "a").await;
    let first = job_of(&t, 1);
    assert!(matches!(
        store::submit_job(&db, &first, Some(key("k", "h1")), i64::MAX)
            .await
            .unwrap(),
        Submitted::Queued(_)
    ));
    let again = store::submit_job(&db, &job_of(&t, 1), Some(key("k", "h1")), i64::MAX)
        .await
        .unwrap();
    assert!(
        matches!(&again, Submitted::Bound(KeyBinding::Job(id)) if *id == first.id),
        "the same request answers the first job: {again:?}"
    );
    let other = store::submit_job(&db, &job_of(&t, 1), Some(key("k", "h2")), i64::MAX)
        .await
        .unwrap();
    assert!(
        matches!(other, Submitted::Bound(KeyBinding::OtherRequest)),
        "{other:?}"
    );
    assert_eq!(
        store::key_binding(&db.pool, &t, key("k", "h1"))
            .await
            .unwrap(),
        Some(KeyBinding::Job(first.id.clone()))
    );
    assert_eq!(
        store::key_binding(&db.pool, &t, key("free", "h1"))
            .await
            .unwrap(),
        None
    );
    let b = tenant(&db, "b").await;
    assert!(
        matches!(
            store::submit_job(&db, &job_of(&b, 1), Some(key("k", "h2")), i64::MAX)
                .await
                .unwrap(),
            Submitted::Queued(_)
        ),
        "keys are per tenant"
    );

    // A claim without a job, as older versions left behind when a request died during the
    // input check, is taken over by the next request with that key.
    sqlx::query("INSERT INTO idempotency_keys (tenant_id, key, request_sha256, created_at) VALUES ($1, 'wedged', 'old', 0)")
        .bind(&t)
        .execute(&db.pool)
        .await
        .unwrap();
    let retry = job_of(&t, 1);
    assert!(matches!(
        store::submit_job(&db, &retry, Some(key("wedged", "h3")), i64::MAX)
            .await
            .unwrap(),
        Submitted::Queued(_)
    ));
    assert_eq!(
        store::job_id_by_idempotency_key(&db, &t, "wedged")
            .await
            .unwrap(),
        Some(retry.id)
    );
    let listed = store::list_jobs(&db, &t, None, None, 100).await.unwrap();
    assert_eq!(listed.len(), 2, "one job per accepted request");
}

async fn concurrent_requests_with_one_key_make_one_job(db: Db) {
    let t = tenant(&db, "a").await;
    let mut tasks = Vec::new();
    for _ in 0..8 {
        let db = db.clone();
        let job = job_of(&t, 1);
        tasks.push(tokio::spawn(async move {
            store::submit_job(&db, &job, Some(key("k", "h")), i64::MAX)
                .await
                .unwrap()
        }));
    }
    let mut queued = Vec::new();
    let mut bound = Vec::new();
    for task in tasks {
        match task.await.unwrap() {
            Submitted::Queued(row) => queued.push(row.id.to_string()),
            Submitted::Bound(KeyBinding::Job(id)) => bound.push(id),
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!(queued.len(), 1, "exactly one request makes the job");
    assert!(bound.iter().all(|id| *id == queued[0]), "{bound:?}");
    assert_eq!(
        store::list_jobs(&db, &t, None, None, 100)
            .await
            .unwrap()
            .len(),
        1
    );
}

async fn the_tenant_limit_holds_under_concurrent_submissions(db: Db) {
    let t = tenant(&db, "a").await;
    let limit = 20;
    let mut tasks = Vec::new();
    for _ in 0..30 {
        let db = db.clone();
        let job = job_of(&t, 1);
        tasks.push(tokio::spawn(async move {
            store::submit_job(&db, &job, None, limit).await.unwrap()
        }));
    }
    let (mut queued, mut full) = (0, 0);
    for task in tasks {
        match task.await.unwrap() {
            Submitted::Queued(_) => queued += 1,
            Submitted::TenantFull { active } => {
                assert_eq!(active, limit);
                full += 1;
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    assert_eq!((queued, full), (limit, 10));
    assert_eq!(store::active_job_count(&db.pool, &t).await.unwrap(), limit);
    let other = tenant(&db, "b").await;
    assert!(
        matches!(
            store::submit_job(&db, &job_of(&other, 1), None, limit)
                .await
                .unwrap(),
            Submitted::Queued(_)
        ),
        "the limit is per tenant"
    );
}

async fn an_unknown_stored_status_is_a_typed_error(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 1).await;
    sqlx::query("UPDATE jobs SET status = 'frozen' WHERE id = $1")
        .bind(&id)
        .execute(&db.pool)
        .await
        .unwrap();
    let read = store::job_by_id(&db, &t, &id).await;
    assert!(
        matches!(&read, Err(StoreError::UnknownStatus(s)) if s == "frozen"),
        "{read:?}"
    );
    assert!(matches!(
        store::list_jobs(&db, &t, None, None, 10).await,
        Err(StoreError::UnknownStatus(_))
    ));
}

async fn progress_is_cleared_when_an_attempt_ends(db: Db) {
    let t = tenant(&db, "a").await;
    let id = new_job(&db, &t, 3).await;
    let progress = |stage: &str| api::Progress {
        stage: stage.into(),
        fraction: 0.0,
        iteration: None,
        residual: None,
    };
    let view = |row: store::JobRow| server::views::job_view(&row, &[]);
    let c1 = claimed(&db, "w", LEASE_MS).await.unwrap();
    queue::append_progress(&db, &c1.lease, &progress("simulate"))
        .await
        .unwrap()
        .unwrap();
    let running = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(
        view(running).progress.map(|p| p.stage).as_deref(),
        Some("simulate")
    );
    let retry = Outcome::Retry {
        code: "storage_error".into(),
        message: "down".into(),
        delay_ms: 0,
    };
    assert!(queue::finish_attempt(&db, &c1.lease, &retry).await.unwrap());
    let requeued = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(requeued.status, JobStatus::Queued);
    assert_eq!(
        view(requeued).progress,
        None,
        "a re-queued job shows no stale stage"
    );

    let c2 = claimed(&db, "w", LEASE_MS).await.unwrap();
    queue::append_progress(&db, &c2.lease, &progress("export"))
        .await
        .unwrap()
        .unwrap();
    assert!(
        queue::finish_attempt(
            &db,
            &c2.lease,
            &Outcome::Succeeded {
                artifacts: vec![],
                verification: None,
            }
        )
        .await
        .unwrap()
    );
    let done = store::job_by_id(&db, &t, &id).await.unwrap().unwrap();
    assert_eq!(done.status, JobStatus::Succeeded);
    assert_eq!(
        view(done).progress,
        None,
        "a finished job shows no progress"
    );
    // The log still holds every progress event that was reported.
    let events = store::events_after(&db, &id, 0, 100).await.unwrap();
    assert_eq!(events.iter().filter(|e| e.kind == "progress").count(), 2);
}

/// Three jobs of tenant `a`, two of them succeeded with 2 and 3 artifacts; answers the tenant.
async fn three_jobs_two_with_artifacts(db: &Db) -> String {
    let t = tenant(db, "a").await;
    for _ in 0..3 {
        new_job(db, &t, 1).await;
    }
    let names = ["deployed.glb", "pattern.svg", "report.json"];
    for n in [2, 3] {
        let c = claimed(db, "w", LEASE_MS).await.unwrap();
        let outcome = Outcome::Succeeded {
            artifacts: names[..n].iter().map(|a| artifact(a, 1)).collect(),
            verification: None,
        };
        assert!(queue::finish_attempt(db, &c.lease, &outcome).await.unwrap());
    }
    t
}

async fn a_page_carries_each_job_with_its_own_artifacts(db: Db) {
    let t = three_jobs_two_with_artifacts(&db).await;
    let page = store::list_jobs(&db, &t, None, None, 10).await.unwrap();
    assert_eq!(page.len(), 3, "one entry per job, however many artifacts");
    for (row, artifacts) in &page {
        assert_eq!(
            *artifacts,
            store::artifacts_of(&db, &row.id.to_string()).await.unwrap(),
            "the page's artifacts of {} are its own",
            row.id
        );
    }
    let mut counts: Vec<usize> = page.iter().map(|(_, a)| a.len()).collect();
    counts.sort();
    assert_eq!(counts, [0, 2, 3]);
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
    idempotency_keys_bind_one_job_per_request,
    concurrent_requests_with_one_key_make_one_job,
    the_tenant_limit_holds_under_concurrent_submissions,
    an_unknown_stored_status_is_a_typed_error,
    progress_is_cleared_when_an_attempt_ends,
    a_page_carries_each_job_with_its_own_artifacts,
);

/// Counts the statements that name the artifacts table among those sqlx runs under it (its
/// `sqlx::query` events, one per statement), so that a connection's set-up is not counted.
struct StatementCounter(std::sync::Arc<std::sync::atomic::AtomicUsize>);

/// The text of an event's fields.
#[derive(Default)]
struct FieldText(String);

impl tracing::field::Visit for FieldText {
    fn record_debug(&mut self, _: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        self.0.push_str(&format!("{value:?} "));
    }
}

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for StatementCounter {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        if event.metadata().target() != "sqlx::query" {
            return;
        }
        let mut text = FieldText::default();
        event.record(&mut text);
        if text.0.contains("artifacts") {
            self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        }
    }
}

/// A page of jobs and their artifacts is one statement, not one more per job (issue 15 section
/// 5). PostgreSQL only: its statements run, and log, in the caller's task, so a subscriber set
/// for this thread of a current-thread runtime sees exactly this test's statements, whereas
/// SQLite's run on the connection's own thread.
#[tokio::test]
async fn a_page_of_jobs_is_one_statement_postgres() {
    use tracing_subscriber::layer::SubscriberExt;
    let Some(db) = crate::common::postgres_db().await else {
        return;
    };
    let t = three_jobs_two_with_artifacts(&db).await;
    let statements = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let counter = tracing_subscriber::registry().with(StatementCounter(statements.clone()));
    let page = {
        let _on_this_thread = tracing::subscriber::set_default(counter);
        store::list_jobs(&db, &t, None, None, 10).await.unwrap()
    };
    assert_eq!(page.len(), 3);
    assert_eq!(
        page.iter().map(|(_, a)| a.len()).sum::<usize>(),
        5,
        "the page carries its artifacts"
    );
    assert_eq!(
        statements.load(std::sync::atomic::Ordering::SeqCst),
        1,
        "statements on artifacts run to read a page of three jobs"
    );
}
