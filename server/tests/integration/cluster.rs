//! Several processes on shared stores: a worker killed mid-job, two workers on one database,
//! S3-compatible artifact storage, and signed webhooks.

use crate::common;

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use api::{JobEvent, JobStatus, SubmitOptions};
use e2e::{Process, dome_obj, fast_env, small_params, submit_dome};
use futures::StreamExt;
use sha2::{Digest, Sha256};

/// An API-only server and `workers` worker processes on one data dir (and database URL).
struct Cluster {
    api: Process,
    workers: Vec<Process>,
    client: api::Client,
    _dir: tempfile::TempDir,
}

fn cluster(database_url: Option<&str>, workers: usize, env: &[(&str, String)]) -> Cluster {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().to_str().unwrap().to_string();
    let mut store_args = vec!["--data-dir".to_string(), data_dir];
    if let Some(url) = database_url {
        store_args.push("--database-url".into());
        store_args.push(url.into());
    }
    let mut all_env = fast_env();
    all_env.extend(env.iter().cloned());
    let mut api_args: Vec<&str> = vec!["serve", "--listen", "127.0.0.1:0", "--workers", "0"];
    api_args.extend(store_args.iter().map(String::as_str));
    let api = Process::start(&api_args, &all_env);
    let base_url = api.base_url();
    let client = api::Client::new(base_url, Some(api.initial_key()));
    let mut worker_args: Vec<&str> = vec!["worker"];
    worker_args.extend(store_args.iter().map(String::as_str));
    let workers = (0..workers)
        .map(|_| Process::start(&worker_args, &all_env))
        .collect();
    Cluster {
        api,
        workers,
        client,
        _dir: dir,
    }
}

/// Waits (bounded) until `f` holds; process logs arrive on reader threads.
async fn eventually(what: &str, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "timed out waiting for {what}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn killed_worker_job_is_finished_by_another(database_url: Option<&str>) {
    let mut c = cluster(
        database_url,
        2,
        &[
            ("AUXETIC_TEST_STAGE_DELAY_MS", "300".into()),
            ("AUXETIC_LEASE_MS", "1200".into()),
        ],
    );
    let job = submit_dome(&c.client).await;
    let mut stream = std::pin::pin!(c.client.events(job.id, None).await.unwrap());
    while let Some(e) = stream.next().await {
        if let JobEvent::Progress { .. } = e.unwrap() {
            break;
        }
    }
    let id = job.id.to_string();
    let mut holder = None;
    eventually("the worker holding the job", || {
        holder = c.workers.iter().position(|w| {
            w.attempts_started()
                .iter()
                .any(|(j, a)| *j == id && *a == 1)
        });
        holder.is_some()
    })
    .await;
    let holder = holder.unwrap();
    c.workers[holder].kill(); // SIGKILL: no cleanup, the lease simply runs out.

    let mut statuses = Vec::new();
    let done = loop {
        match tokio::time::timeout(Duration::from_secs(120), stream.next())
            .await
            .expect("stalled")
            .expect("stream ended")
            .unwrap()
        {
            JobEvent::Status { data, .. } => statuses.push((data.status, data.attempt)),
            JobEvent::Progress { .. } => {}
            JobEvent::Done(job) => break *job,
            JobEvent::Reconnect(r) => panic!("the API process shut down: {r:?}"),
        }
    };
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
    assert_eq!(done.attempt, 2, "the second attempt finished the job");
    assert_eq!(
        statuses,
        vec![(JobStatus::Running, 2), (JobStatus::Succeeded, 2)]
    );
    let survivor = &c.workers[1 - holder];
    assert!(survivor.attempts_started().contains(&(id.clone(), 2)));
    for a in &done.artifacts {
        let d = c.client.artifact(job.id, &a.name).await.unwrap();
        assert_eq!(
            hex::encode(Sha256::digest(&d.bytes)),
            a.sha256,
            "the listed artifacts are the ones served"
        );
    }
    let _ = &c.api;
}

async fn two_workers_never_run_the_same_attempt(database_url: Option<&str>) {
    let c = cluster(
        database_url,
        2,
        &[("AUXETIC_TEST_STAGE_DELAY_MS", "20".into())],
    );
    let mut ids = BTreeSet::new();
    for _ in 0..8 {
        ids.insert(submit_dome(&c.client).await.id.to_string());
    }
    for id in &ids {
        let done = c.client.wait(id.parse().unwrap()).await.unwrap();
        assert_eq!(done.status, JobStatus::Succeeded);
        assert_eq!(done.attempt, 1);
    }
    let mut started = Vec::new();
    eventually("both workers' logs", || {
        started = c
            .workers
            .iter()
            .flat_map(|w| w.attempts_started())
            .collect();
        started.len() >= ids.len()
    })
    .await;
    let unique: BTreeSet<_> = started.iter().cloned().collect();
    assert_eq!(
        unique.len(),
        started.len(),
        "an attempt ran twice: {started:?}"
    );
    assert_eq!(
        started
            .iter()
            .map(|(j, _)| j.clone())
            .collect::<BTreeSet<_>>(),
        ids
    );
}

/// An API process killed while it checks a submission leaves no job and no claim behind: a
/// retry with the same idempotency key, to the restarted service, makes exactly one job.
async fn api_killed_mid_check_leaves_the_key_free(database_url: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    let mut args = vec![
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--workers",
        "0",
        "--data-dir",
        dir.path().to_str().unwrap(),
    ];
    if let Some(url) = database_url {
        args.extend(["--database-url", url]);
    }
    let mut slow_env = fast_env();
    slow_env.push(("AUXETIC_TEST_CHECK_DELAY_MS", "60000".into()));
    let mut first = Process::start(&args, &slow_env);
    let url = first.base_url();
    let key = first.initial_key();
    let options = SubmitOptions {
        idempotency_key: Some("order-9".into()),
        webhook_url: None,
    };
    let submit = |client: api::Client, options: SubmitOptions| async move {
        client
            .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
            .await
    };
    let client = api::Client::new(url, Some(key.clone()));
    let pending = tokio::spawn(submit(client, options.clone()));
    eventually("the submission's input check", || {
        first
            .lines
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains("checking the submitted mesh"))
    })
    .await;
    first.kill();
    assert!(
        pending.await.unwrap().is_err(),
        "the killed server answered nothing"
    );

    let second = Process::start(&args, &fast_env());
    let client = api::Client::new(second.base_url(), Some(key));
    let job = submit(client.clone(), options.clone()).await.unwrap();
    let replayed = submit(client.clone(), options).await.unwrap();
    assert_eq!(replayed.id, job.id);
    let page = client.list_jobs(None, None, None).await.unwrap();
    assert_eq!(
        page.jobs.iter().map(|j| j.id).collect::<Vec<_>>(),
        vec![job.id],
        "exactly one job"
    );
}

/// The S3 endpoint of the test server (moto, started by `.ci/run`); required in CI.
fn s3_endpoint() -> Option<String> {
    match std::env::var("AUXETIC_TEST_S3_ENDPOINT") {
        Ok(url) if !url.is_empty() => Some(url),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "AUXETIC_TEST_S3_ENDPOINT must be set in CI (for example http://127.0.0.1:5000)"
            );
            eprintln!("AUXETIC_TEST_S3_ENDPOINT is unset: skipping the S3 test outside CI");
            None
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn artifacts_on_s3_compatible_storage() {
    let Some(endpoint) = s3_endpoint() else {
        return;
    };
    let bucket = format!("auxetic-test-{}", uuid::Uuid::now_v7().simple());
    let http = reqwest::Client::new();
    // moto accepts unsigned requests: create the bucket directly.
    let created = http
        .put(format!("{endpoint}/{bucket}"))
        .send()
        .await
        .unwrap();
    assert!(
        created.status().is_success(),
        "cannot create bucket: {}",
        created.status()
    );
    let dir = tempfile::tempdir().unwrap();
    let mut env = fast_env();
    env.extend([
        ("AWS_ENDPOINT_URL", endpoint.clone()),
        ("AWS_ALLOW_HTTP", "true".into()),
        ("AWS_ACCESS_KEY_ID", "test".into()),
        ("AWS_SECRET_ACCESS_KEY", "test".into()),
        ("AWS_REGION", "us-east-1".into()),
        ("AWS_VIRTUAL_HOSTED_STYLE_REQUEST", "false".into()),
    ]);
    let artifacts_url = format!("s3://{bucket}/service");
    let server = Process::start(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            dir.path().to_str().unwrap(),
            "--artifacts-url",
            &artifacts_url,
        ],
        &env,
    );
    let client = api::Client::new(server.base_url(), Some(server.initial_key()));
    assert!(
        !dir.path().join("initial-api-key").exists(),
        "the key file is written only with local storage"
    );
    let job = submit_dome(&client).await;
    let done = client.wait(job.id).await.unwrap();
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
    for a in &done.artifacts {
        let d = client.artifact(job.id, &a.name).await.unwrap();
        assert_eq!(hex::encode(Sha256::digest(&d.bytes)), a.sha256);
    }
    let listing = http
        .get(format!(
            "{endpoint}/{bucket}?list-type=2&prefix=service/tenants/"
        ))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        listing.contains(&format!("/jobs/{}/input/mesh", job.id)),
        "the mesh is stored under the tenant and job: {listing}"
    );
    for a in &done.artifacts {
        assert!(listing.contains(&format!(
            "/jobs/{}/attempts/{}/{}",
            job.id, done.attempt, a.name
        )));
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn webhooks_are_signed_and_retried() {
    use axum::http::{HeaderMap, StatusCode};
    use std::sync::{Arc, Mutex};
    let received: Arc<Mutex<Vec<(HeaderMap, String)>>> = Arc::default();
    let sink = received.clone();
    let app = axum::Router::new().route(
        "/hook",
        axum::routing::post(move |headers: HeaderMap, body: String| {
            let sink = sink.clone();
            async move {
                let mut all = sink.lock().unwrap();
                all.push((headers, body));
                // Fail the first delivery to exercise the retry.
                if all.len() == 1 {
                    StatusCode::SERVICE_UNAVAILABLE
                } else {
                    StatusCode::NO_CONTENT
                }
            }
        }),
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let hook_url = format!("http://{}/hook", listener.local_addr().unwrap());
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });

    // The receiver is on loopback: this set-up opts in to private networks.
    let server = e2e::Server::start(&["--webhook-allow-private-networks"], &[]);
    let secret_out = std::process::Command::new(e2e::auxetic_bin())
        .args([
            "tenants",
            "webhook",
            "--tenant",
            "default",
            "--data-dir",
            server.data_dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let secret = String::from_utf8(secret_out.stdout)
        .unwrap()
        .trim()
        .to_string();
    assert!(secret.starts_with("whsec_"));
    let options = SubmitOptions {
        idempotency_key: None,
        webhook_url: Some(hook_url),
    };
    let job = server
        .client
        .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
        .await
        .unwrap();
    server.client.wait(job.id).await.unwrap();
    eventually("two webhook deliveries", || {
        received.lock().unwrap().len() >= 2
    })
    .await;
    let all = received.lock().unwrap().clone();
    let header = |h: &HeaderMap, n: &str| h.get(n).unwrap().to_str().unwrap().to_string();
    assert_eq!(
        header(&all[0].0, "webhook-id"),
        header(&all[1].0, "webhook-id"),
        "a retry keeps the message id"
    );
    for (headers, body) in &all {
        let id = header(headers, "webhook-id");
        let timestamp: i64 = header(headers, "webhook-timestamp").parse().unwrap();
        let expected = server::webhooks::signature(&secret, &id, timestamp, body).unwrap();
        assert_eq!(header(headers, "webhook-signature"), expected);
        let payload: serde_json::Value = serde_json::from_str(body).unwrap();
        assert_eq!(payload["type"], "job.succeeded");
        assert_eq!(payload["data"]["id"], job.id.to_string());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_create_on_an_existing_postgres_database_is_quiet() {
    let Some(url) = common::postgres_schema_url().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The second run finds the migration table already there: no server notice may reach stderr.
    for run in 0..2 {
        let out = std::process::Command::new(e2e::auxetic_bin())
            .args([
                "keys",
                "create",
                "--tenant",
                "quiet",
                "--database-url",
                &url,
            ])
            .arg("--data-dir")
            .arg(dir.path())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "run {run}: {stderr}");
        assert!(String::from_utf8_lossy(&out.stdout).starts_with("ak_"));
        assert!(!stderr.contains("already exists"), "run {run}: {stderr}");
        assert!(!stderr.contains("_sqlx_migrations"), "run {run}: {stderr}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_empty_stage_delay_is_the_same_as_unset() {
    let server = e2e::Server::start(&[], &[("AUXETIC_TEST_STAGE_DELAY_MS", String::new())]);
    let job = submit_dome(&server.client).await;
    let done = server.client.wait(job.id).await.unwrap();
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
}

/// A loopback receiver that counts the requests it gets and answers each with `status`.
async fn counting_receiver(
    status: axum::http::StatusCode,
) -> (String, std::sync::Arc<std::sync::atomic::AtomicUsize>) {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let count = Arc::new(AtomicUsize::new(0));
    let seen = count.clone();
    let app = axum::Router::new().route(
        "/hook",
        axum::routing::post(move || {
            seen.fetch_add(1, Ordering::SeqCst);
            async move { status }
        }),
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let port = listener.local_addr().unwrap().port();
    tokio::spawn(async move { axum::serve(listener, app).await.unwrap() });
    (format!("{port}"), count)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn webhooks_to_private_networks_are_refused_by_default() {
    let server = e2e::Server::start(&[], &[]);
    for url in [
        "http://127.0.0.1:9/hook".to_string(),
        "http://[::1]:9/hook".into(),
        "http://169.254.169.254/latest/meta-data".into(),
        "http://10.0.0.8/hook".into(),
        "http://localhost:9/hook".into(),
    ] {
        let options = SubmitOptions {
            idempotency_key: None,
            webhook_url: Some(url.clone()),
        };
        let e = server
            .client
            .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
            .await
            .unwrap_err();
        let api::ClientError::Problem(p) = e else {
            panic!("{url}: expected a problem, got {e:?}")
        };
        assert_eq!(p.status, 422, "{url}");
        assert_eq!(p.code, "webhook_url_not_public", "{url}: {p:?}");
        assert_eq!(p.field.as_deref(), Some("webhook_url"));
    }
    let long = SubmitOptions {
        idempotency_key: None,
        webhook_url: Some(format!("https://example.com/{}", "a".repeat(3000))),
    };
    let api::ClientError::Problem(p) = server
        .client
        .submit(dome_obj(), "dome.obj", Some(&small_params()), &long)
        .await
        .unwrap_err()
    else {
        panic!("expected a problem")
    };
    assert_eq!(p.code, "webhook_url_too_long", "{p:?}");

    // The tenant-wide URL is held to the same policy, and the opt-in lifts it.
    let set = |url: &str, opt_in: bool| {
        let mut command = std::process::Command::new(e2e::auxetic_bin());
        command
            .args(["tenants", "webhook", "--tenant", "default", "--url", url])
            .arg("--data-dir")
            .arg(&server.data_dir);
        if opt_in {
            command.arg("--webhook-allow-private-networks");
        }
        command.output().unwrap()
    };
    let refused = set("http://127.0.0.1:9/hook", false);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("public addresses only"));
    assert!(set("http://127.0.0.1:9/hook", true).status.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn delivery_refuses_a_name_that_resolves_to_a_private_address() {
    use server::webhook_url::WebhookPolicy;
    use std::sync::atomic::Ordering;
    // The machine's host name resolves to loopback (through /etc/hosts), as a rebound name
    // would: accepted when it was stored (say it resolved elsewhere then), it must still not be
    // called at delivery.
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .unwrap()
        .trim()
        .to_string();
    let resolves_to_loopback = tokio::net::lookup_host((name.as_str(), 80))
        .await
        .is_ok_and(|mut a| a.any(|a| a.ip().is_loopback()));
    assert!(
        resolves_to_loopback,
        "this test needs the host name {name} to resolve to loopback, as on Debian and in containers"
    );
    let (port, received) = counting_receiver(axum::http::StatusCode::NO_CONTENT).await;
    let (db, _dir) = common::sqlite_db().await;
    let tenant = server::store::ensure_tenant(&db, "hooks").await.unwrap();
    let url = format!("http://{name}:{port}/hook");
    sqlx::query("INSERT INTO webhook_outbox (id, tenant_id, job_id, url, body, attempts, next_attempt_at, created_at) VALUES ('msg_1', $1, 'job', $2, '{}', 0, 0, 0)")
        .bind(&tenant.id)
        .bind(&url)
        .execute(&db.pool)
        .await
        .unwrap();
    let strict = WebhookPolicy::default();
    let delivered =
        server::webhooks::deliver_due(&db, &server::webhooks::delivery_client(strict), strict)
            .await
            .unwrap();
    assert_eq!(delivered, 0);
    assert_eq!(
        received.load(Ordering::SeqCst),
        0,
        "the receiver was not called"
    );
    let last_error: Option<String> =
        sqlx::query_scalar("SELECT last_error FROM webhook_outbox WHERE id = 'msg_1'")
            .fetch_one(&db.pool)
            .await
            .unwrap();
    assert!(
        last_error
            .as_deref()
            .is_some_and(|e| e.contains("public addresses only")),
        "{last_error:?}"
    );

    // With the opt-in the same row is delivered (made due again first).
    sqlx::query("UPDATE webhook_outbox SET next_attempt_at = 0 WHERE id = 'msg_1'")
        .execute(&db.pool)
        .await
        .unwrap();
    let open = WebhookPolicy {
        allow_private_networks: true,
    };
    let delivered =
        server::webhooks::deliver_due(&db, &server::webhooks::delivery_client(open), open)
            .await
            .unwrap();
    assert_eq!(delivered, 1);
    assert_eq!(received.load(Ordering::SeqCst), 1);
}

/// A receiver that never answers 2xx is tried 12 times in all, after 5 s, doubling up to ten
/// minutes (the README's schedule), and the message then stays in the outbox with its last error.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_webhook_is_tried_twelve_times_on_the_documented_schedule() {
    use server::webhook_url::WebhookPolicy;
    use std::sync::atomic::Ordering;
    let (port, received) = counting_receiver(axum::http::StatusCode::SERVICE_UNAVAILABLE).await;
    let (db, _dir) = common::sqlite_db().await;
    let tenant = server::store::ensure_tenant(&db, "hooks").await.unwrap();
    sqlx::query("INSERT INTO webhook_outbox (id, tenant_id, job_id, url, body, attempts, next_attempt_at, created_at) VALUES ('msg_1', $1, 'job', $2, '{}', 0, 0, 0)")
        .bind(&tenant.id)
        .bind(format!("http://127.0.0.1:{port}/hook"))
        .execute(&db.pool)
        .await
        .unwrap();
    // The receiver is on loopback: this set-up opts in to private networks.
    let policy = WebhookPolicy {
        allow_private_networks: true,
    };
    let http = server::webhooks::delivery_client(policy);
    let mut delays_s = Vec::new();
    // Two passes more than the tries: the row must not be taken again once they are used up.
    for _ in 0..14 {
        let before_ms = server::db::now_ms();
        let delivered = server::webhooks::deliver_due(&db, &http, policy)
            .await
            .unwrap();
        assert_eq!(delivered, 0);
        let (attempts, due_ms): (i64, i64) = sqlx::query_as(
            "SELECT attempts, next_attempt_at FROM webhook_outbox WHERE id = 'msg_1'",
        )
        .fetch_one(&db.pool)
        .await
        .unwrap();
        if due_ms > 0 {
            // Rounded to whole seconds: the pass itself takes milliseconds.
            delays_s.push(((due_ms - before_ms) as f64 / 1000.0).round() as i64);
        }
        assert!(attempts <= 12, "{attempts} attempts");
        // Make the row due again, as the clock would.
        sqlx::query("UPDATE webhook_outbox SET next_attempt_at = 0 WHERE id = 'msg_1'")
            .execute(&db.pool)
            .await
            .unwrap();
    }
    assert_eq!(received.load(Ordering::SeqCst), 12, "tries in all");
    assert_eq!(
        delays_s,
        [5, 10, 20, 40, 80, 160, 320, 600, 600, 600, 600, 600],
        "the wait after each failed try"
    );
    // The last try is about 50 minutes after the first: the eleven waits between them.
    assert_eq!(delays_s[..11].iter().sum::<i64>() / 60, 50);
    let (delivered_at, last_error): (Option<i64>, Option<String>) =
        sqlx::query_as("SELECT delivered_at, last_error FROM webhook_outbox WHERE id = 'msg_1'")
            .fetch_one(&db.pool)
            .await
            .unwrap();
    assert_eq!(delivered_at, None);
    assert!(
        last_error.as_deref().is_some_and(|e| e.contains("503")),
        "{last_error:?}"
    );
}

both_databases! {
    killed_worker => killed_worker_job_is_finished_by_another();
    api_killed_mid_check => api_killed_mid_check_leaves_the_key_free();
    two_workers => two_workers_never_run_the_same_attempt();
}
