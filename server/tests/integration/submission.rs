//! Submissions through the HTTP router in process, on both databases: a request dropped during
//! its input check leaves its idempotency key free, and the per-tenant limit holds under
//! concurrent submissions.

use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use http_body_util::BodyExt;
use server::db::Db;
use server::http::{AppState, Limits};
use tower::ServiceExt;

/// The API's router on `db` with local storage in `dir`, a tenant limit of `active_max` and a
/// test delay of `check_delay_ms` before every input check; and the default tenant's key.
async fn api(
    db: Db,
    dir: &std::path::Path,
    active_max: i64,
    check_delay_ms: u64,
) -> (axum::Router, String) {
    let key = server::store::create_api_key(&db, "default").await.unwrap();
    let (_tx, shutdown) = tokio::sync::watch::channel(false);
    // The sender may go: a closed channel keeps its last value, false.
    let state = AppState {
        db,
        storage: server::storage::Storage::open(None, dir).unwrap(),
        hub: server::hub::Hub::new(),
        webhook_policy: server::webhook_url::WebhookPolicy::default(),
        limits: Limits {
            body_bytes_max: 1 << 24,
            mesh_bytes_max: 1 << 23,
            faces_max: 100_000,
            triangles_max: 200_000,
            tenant_active_jobs_max: active_max,
            attempts_max: 1,
            sse_poll_ms: 100,
        },
        shutdown,
        test_check_delay_ms: check_delay_ms,
    };
    (server::http::router(state), key)
}

/// A `POST /v1/jobs` of the small dome, with `idempotency_key` when given.
fn submission(key: &str, idempotency_key: Option<&str>) -> Request<Body> {
    let boundary = "auxetic-test-boundary";
    let mut body = Vec::new();
    body.extend_from_slice(
        format!(
            "--{boundary}\r\nContent-Disposition: form-data; name=\"mesh\"; filename=\"dome.obj\"\r\n\
             Content-Type: application/octet-stream\r\n\r\n"
        )
        .as_bytes(),
    );
    body.extend_from_slice(&e2e::dome_obj());
    body.extend_from_slice(
        format!(
            "\r\n--{boundary}\r\nContent-Disposition: form-data; name=\"params\"\r\n\
             Content-Type: application/json\r\n\r\n{{\"triangles_target\": 200}}\r\n--{boundary}--\r\n"
        )
        .as_bytes(),
    );
    let mut request = Request::post("/v1/jobs")
        .header(header::AUTHORIZATION, format!("Bearer {key}"))
        .header(
            header::CONTENT_TYPE,
            format!("multipart/form-data; boundary={boundary}"),
        );
    if let Some(k) = idempotency_key {
        request = request.header("idempotency-key", k);
    }
    request.body(Body::from(body)).unwrap()
}

/// The ids of the tenant's jobs, from `GET /v1/jobs`.
async fn job_ids(router: &axum::Router, key: &str) -> Vec<String> {
    let response = router
        .clone()
        .oneshot(
            Request::get("/v1/jobs?page_size=100")
                .header(header::AUTHORIZATION, format!("Bearer {key}"))
                .body(Body::empty())
                .unwrap(),
        )
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    let page: api::JobPage =
        serde_json::from_slice(&response.into_body().collect().await.unwrap().to_bytes()).unwrap();
    page.jobs.into_iter().map(|j| j.id.to_string()).collect()
}

/// The job of a 202 answer.
async fn accepted_job(response: axum::response::Response) -> api::Job {
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    serde_json::from_slice(&response.into_body().collect().await.unwrap().to_bytes()).unwrap()
}

async fn a_request_dropped_mid_check_leaves_its_key_free(db: Db) {
    let dir = tempfile::tempdir().unwrap();
    let (router, key) = api(db, dir.path(), 20, 1000).await;
    // The client hangs up while the mesh is checked: the handler's future is dropped there.
    let dropped = tokio::time::timeout(
        Duration::from_millis(250),
        router.clone().oneshot(submission(&key, Some("order-1"))),
    )
    .await;
    assert!(dropped.is_err(), "the request was still in its check");
    assert!(
        job_ids(&router, &key).await.is_empty(),
        "no job before the check passed"
    );

    let retry = accepted_job(
        router
            .clone()
            .oneshot(submission(&key, Some("order-1")))
            .await
            .unwrap(),
    )
    .await;
    let replay = router
        .clone()
        .oneshot(submission(&key, Some("order-1")))
        .await
        .unwrap();
    assert_eq!(replay.headers().get("idempotent-replayed").unwrap(), "true");
    assert_eq!(accepted_job(replay).await.id, retry.id);
    assert_eq!(job_ids(&router, &key).await, vec![retry.id.to_string()]);

    // Same key, another body: the documented 422.
    let mut other = submission(&key, Some("order-1"));
    *other.body_mut() = {
        let boundary = "auxetic-test-boundary";
        let mut body = format!(
            "--{boundary}\r\nContent-Disposition: form-data; name=\"mesh\"; filename=\"other.obj\"\r\n\r\n"
        )
        .into_bytes();
        body.extend_from_slice(&e2e::dome_obj());
        body.extend_from_slice(format!("\r\n--{boundary}--\r\n").as_bytes());
        Body::from(body)
    };
    let reused = router.clone().oneshot(other).await.unwrap();
    assert_eq!(reused.status(), StatusCode::UNPROCESSABLE_ENTITY);
    let problem: api::Problem =
        serde_json::from_slice(&reused.into_body().collect().await.unwrap().to_bytes()).unwrap();
    assert_eq!(problem.code, "idempotency_key_reused");
}

async fn thirty_concurrent_submissions_meet_a_limit_of_twenty(db: Db) {
    let dir = tempfile::tempdir().unwrap();
    let (router, key) = api(db, dir.path(), 20, 0).await;
    let mut tasks = Vec::new();
    for _ in 0..30 {
        let request = submission(&key, None);
        let router = router.clone();
        tasks.push(tokio::spawn(async move {
            router.oneshot(request).await.unwrap()
        }));
    }
    let (mut accepted, mut refused) = (0, 0);
    for task in tasks {
        let response = task.await.unwrap();
        match response.status() {
            StatusCode::ACCEPTED => accepted += 1,
            StatusCode::TOO_MANY_REQUESTS => {
                assert!(response.headers().contains_key(header::RETRY_AFTER));
                refused += 1;
            }
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!((accepted, refused), (20, 10));
    assert_eq!(job_ids(&router, &key).await.len(), 20);
    let objects = walk(&dir.path().join("objects"));
    assert_eq!(objects, 20, "a refused submission leaves no stored mesh");
}

/// How many files lie below `dir`.
fn walk(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir).map_or(0, |entries| {
        entries
            .flatten()
            .map(|e| {
                if e.path().is_dir() {
                    walk(&e.path())
                } else {
                    1
                }
            })
            .sum()
    })
}

both_backends!(
    a_request_dropped_mid_check_leaves_its_key_free,
    thirty_concurrent_submissions_meet_a_limit_of_twenty,
);
