//! Faults on running jobs, through the API of the real binary: a cancel in every stage (with its
//! latency), SIGTERM and SIGKILL in every stage, and the drain of a shutdown's grace period.
//!
//! The test-only stage delay (`AUXETIC_TEST_STAGE_DELAY_MS`) makes every stage last at least that
//! long after its first progress event, so a test that saw the event acts while that stage runs;
//! the stop then comes from the stage's own next cancellation check.

use std::time::{Duration, Instant};

use api::{JobEvent, JobStatus};
use e2e::{Server, small_params, submit_dome};
use futures::{Stream, StreamExt};
use solver::progress::Stage;

/// The stages of the pipeline in the order they run, as the API names them.
fn stage_names() -> [&'static str; 10] {
    Stage::ALL.map(Stage::name)
}

/// How long a cancel may take from the request to the terminal event.
const CANCEL_LATENCY_MAX: Duration = Duration::from_secs(2);

/// The production lease (`--lease-ms`), renewed every 10 s. The cancel tests run with it rather
/// than the harness's short lease, whose heartbeat every 500 ms would deliver a cancel in time
/// by itself: with this one only the cancel poll can meet `CANCEL_LATENCY_MAX`.
pub const DEFAULT_LEASE_MS: &str = "30000";

/// The environment of a cancel test: the production lease and the given test stage delay.
pub fn cancel_env(stage_delay_ms: &str) -> [(&'static str, String); 2] {
    [
        ("AUXETIC_LEASE_MS", DEFAULT_LEASE_MS.into()),
        ("AUXETIC_TEST_STAGE_DELAY_MS", stage_delay_ms.into()),
    ]
}

/// The next event of a stream, failing the test if it stalls for a minute.
pub async fn next_event(
    stream: &mut (impl Stream<Item = Result<JobEvent, api::ClientError>> + Unpin),
) -> Option<JobEvent> {
    tokio::time::timeout(Duration::from_secs(60), stream.next())
        .await
        .expect("the event stream stalled")
        .map(|e| e.expect("a well-formed event"))
}

/// Reads events until the first progress event of `stage`; answers the last sequence id read.
pub async fn until_stage(
    stream: &mut (impl Stream<Item = Result<JobEvent, api::ClientError>> + Unpin),
    stage: &str,
) -> u64 {
    loop {
        match next_event(stream).await {
            Some(JobEvent::Progress { seq, data }) if data.stage == stage => return seq,
            Some(JobEvent::Done(job)) => panic!("the job ended before `{stage}`: {job:?}"),
            Some(JobEvent::Reconnect(r)) => panic!("the stream ended before `{stage}`: {r:?}"),
            Some(_) => {}
            None => panic!("the stream ended before `{stage}`"),
        }
    }
}

/// Reads events until `done`; answers the terminal job and the stages of the progress events read.
pub async fn until_done(
    stream: &mut (impl Stream<Item = Result<JobEvent, api::ClientError>> + Unpin),
) -> (api::Job, Vec<String>) {
    let mut stages = Vec::new();
    loop {
        match next_event(stream).await {
            Some(JobEvent::Done(job)) => return (*job, stages),
            Some(JobEvent::Progress { data, .. }) => stages.push(data.stage),
            Some(JobEvent::Status { .. }) => {}
            Some(JobEvent::Reconnect(r)) => panic!("the stream ended without `done`: {r:?}"),
            None => panic!("the stream ended without `done`"),
        }
    }
}

/// Submits the small dome, waits until `stage` runs, cancels and answers the cancel's latency
/// (request to terminal event) after checking that the job ended `cancelled` in that stage and
/// can be deleted at once.
async fn cancel_in_stage(client: &api::Client, stage: &str) -> Duration {
    let job = submit_dome(client).await;
    let mut stream = std::pin::pin!(client.events(job.id, None).await.unwrap());
    until_stage(&mut stream, stage).await;
    let asked = Instant::now();
    let answer = client.cancel(job.id).await.unwrap();
    assert!(answer.cancel_requested, "{stage}: {answer:?}");
    let (done, later) = until_done(&mut stream).await;
    let latency = asked.elapsed();
    assert_eq!(
        done.status,
        JobStatus::Cancelled,
        "cancel in {stage}: {done:?}"
    );
    assert_eq!(
        done.error.as_ref().map(|e| e.code.as_str()),
        Some("cancelled"),
        "cancel in {stage}: {done:?}"
    );
    assert!(done.artifacts.is_empty(), "cancel in {stage}: {done:?}");
    assert!(
        later.iter().all(|s| s == stage),
        "the cancel in {stage} let the job go on to {later:?}"
    );
    assert!(
        latency < CANCEL_LATENCY_MAX,
        "the cancel in {stage} took {latency:?}"
    );
    client.delete(job.id).await.unwrap();
    latency
}

/// One job per stage, run side by side, each cancelled once its stage runs.
async fn cancel_in_every_stage(database_url: Option<&str>) {
    let mut args = database_args(database_url);
    args.extend(["--workers", "10"]);
    let server = Server::start(&args, &cancel_env("1000"));
    let latencies = futures::future::join_all(
        stage_names().map(|stage| cancel_in_stage(&server.client, stage)),
    )
    .await;
    let report: Vec<String> = stage_names()
        .iter()
        .zip(&latencies)
        .map(|(s, l)| format!("{s} {} ms", l.as_millis()))
        .collect();
    eprintln!(
        "cancel latency, request to terminal event ({}): {}",
        database_name(database_url),
        report.join(", ")
    );
}

/// A cancel inside a simulation that lasts by itself (no test pauses): 2000 triangles.
async fn cancel_inside_a_long_simulation(database_url: Option<&str>) {
    let server = Server::start(
        &database_args(database_url),
        &[("AUXETIC_LEASE_MS", DEFAULT_LEASE_MS.into())],
    );
    let client = &server.client;
    let job = submit_long_dome(client).await;
    let mut stream = std::pin::pin!(client.events(job.id, None).await.unwrap());
    until_simulating(&mut stream).await;
    let asked = Instant::now();
    client.cancel(job.id).await.unwrap();
    let (done, _) = until_done(&mut stream).await;
    let latency = asked.elapsed();
    assert_eq!(done.status, JobStatus::Cancelled, "{done:?}");
    assert!(latency < CANCEL_LATENCY_MAX, "the cancel took {latency:?}");
    eprintln!(
        "cancel inside a 2000-triangle simulation ({}): {} ms",
        database_name(database_url),
        latency.as_millis()
    );
    client.delete(job.id).await.unwrap();
}

/// The `--database-url` arguments of a test server: none for SQLite in its data dir.
pub fn database_args(database_url: Option<&str>) -> Vec<&str> {
    match database_url {
        Some(url) => vec!["--database-url", url],
        None => Vec::new(),
    }
}

/// The backend's name, for the figures a test prints.
pub fn database_name(database_url: Option<&str>) -> &'static str {
    if database_url.is_some() {
        "PostgreSQL"
    } else {
        "SQLite"
    }
}

/// A 2000-triangle dome: its simulation lasts several seconds by itself (no test pauses), so a
/// shutdown's grace of 2 s ends inside it.
async fn submit_long_dome(client: &api::Client) -> api::Job {
    let params = api::DesignParams {
        triangles_target: Some(2000),
        ..small_params()
    };
    client
        .submit(
            e2e::dome_obj(),
            "dome.obj",
            Some(&params),
            &api::SubmitOptions::default(),
        )
        .await
        .unwrap()
}

/// Reads events until the simulation has reported a step (it is inside its loop).
async fn until_simulating(
    stream: &mut (impl Stream<Item = Result<JobEvent, api::ClientError>> + Unpin),
) {
    until_stage(stream, "simulate").await;
    loop {
        match next_event(stream).await {
            Some(JobEvent::Progress { data, .. })
                if data.stage == "simulate" && data.iteration.is_some() =>
            {
                return;
            }
            Some(JobEvent::Done(job)) => panic!("the simulation ended too soon: {job:?}"),
            Some(JobEvent::Reconnect(r)) => panic!("the stream ended: {r:?}"),
            Some(_) => {}
            None => panic!("the stream ended"),
        }
    }
}

/// Reads a stream to its end, which must be a `reconnect` event.
async fn until_reconnect(
    stream: &mut (impl Stream<Item = Result<JobEvent, api::ClientError>> + Unpin),
) {
    loop {
        match next_event(stream).await {
            Some(JobEvent::Reconnect(r)) => {
                assert_eq!(r.reason, "shutting_down");
                assert!(r.retry_ms > 0);
                break;
            }
            Some(JobEvent::Done(job)) => panic!("the job ended during the grace: {job:?}"),
            Some(_) => {}
            None => panic!("the stream ended without `reconnect`"),
        }
    }
    assert!(
        next_event(stream).await.is_none(),
        "the stream ends after `reconnect`"
    );
}

/// SIGTERM while the simulation stage runs, with a grace of 2 s that ends inside it. During the
/// grace the API answers, `/readyz` says 503, and event streams (open or new) end with
/// `reconnect`; then the job is handed back: `queued`, no error, the attempt not counted.
/// The static equilibrium check finishes a 2000-triangle design well inside 2 s, so the test
/// stage delay holds the stage open past the grace; the stop at the grace's end cuts it short.
async fn sigterm_during_simulate_hands_the_job_back(database_url: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    let mut args = database_args(database_url);
    args.extend(["--shutdown-grace-s", "2"]);
    let delay = [("AUXETIC_TEST_STAGE_DELAY_MS", "4000".to_string())];
    let mut server = Server::start_in(dir.path(), &args, &delay);
    let client = server.client.clone();
    let job = submit_long_dome(&client).await;
    let mut open = std::pin::pin!(client.events(job.id, None).await.unwrap());
    until_stage(&mut open, "simulate").await;

    server.process.send_sigterm();
    let signalled = Instant::now();
    until_reconnect(&mut open).await;
    let http = reqwest::Client::new();
    let readyz = http
        .get(format!("{}/readyz", server.base_url))
        .send()
        .await
        .unwrap();
    assert_eq!(readyz.status(), 503);
    let problem: api::Problem = readyz.json().await.unwrap();
    assert_eq!(problem.code, "shutting_down");
    let livez = http
        .get(format!("{}/livez", server.base_url))
        .send()
        .await
        .unwrap();
    assert_eq!(livez.status(), 200);
    assert_eq!(
        client.job(job.id).await.unwrap().status,
        JobStatus::Running,
        "the job runs on during the grace"
    );
    let mut late = std::pin::pin!(client.events(job.id, None).await.unwrap());
    until_reconnect(&mut late).await;
    assert!(
        signalled.elapsed() < Duration::from_secs(2),
        "these answers came inside the grace ({:?})",
        signalled.elapsed()
    );

    let status =
        tokio::task::block_in_place(|| server.process.exit_status_within(Duration::from_secs(30)))
            .expect("the process exits after the grace");
    assert!(status.success(), "{status:?}");
    assert!(
        signalled.elapsed() >= Duration::from_secs(2),
        "the job had its grace"
    );

    let mut api_args = args.clone();
    api_args.extend(["--workers", "0"]);
    let api_only = Server::start_in(dir.path(), &api_args, &[]);
    let back = api_only.client.job(job.id).await.unwrap();
    assert_eq!(back.status, JobStatus::Queued, "{back:?}");
    assert_eq!(back.attempt, 1);
    assert!(!back.cancel_requested);
    let mut events = std::pin::pin!(api_only.client.events(job.id, None).await.unwrap());
    let mut statuses = Vec::new();
    while statuses.len() < 3 {
        if let Some(JobEvent::Status { data, .. }) = next_event(&mut events).await {
            statuses.push(data);
        }
    }
    assert_eq!(
        statuses
            .iter()
            .map(|s| (s.status, s.attempt, s.error.is_some()))
            .collect::<Vec<_>>(),
        vec![
            (JobStatus::Queued, 0, false),
            (JobStatus::Running, 1, false),
            (JobStatus::Queued, 1, false),
        ],
        "handed back with no error: {statuses:?}"
    );
}

/// How a test stops the process that runs a job.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Stop {
    /// SIGTERM with no grace: the job is handed back at once.
    Term,
    /// SIGKILL: no clean-up; the lease runs out and the next process claims the job again.
    Kill,
}

/// One job, stopped once in every stage: after each stop a new process on the same data runs it
/// again from the start, and the last run finishes it with one attempt's artifacts.
async fn stop_in_every_stage(stop: Stop, database_url: Option<&str>) {
    let dir = tempfile::tempdir().unwrap();
    // A hand-back does not count against the job, so SIGTERM keeps the default of three
    // attempts; a killed attempt counts, so SIGKILL needs room for ten.
    let mut args = database_args(database_url);
    args.extend(["--shutdown-grace-s", "0"]);
    if stop == Stop::Kill {
        args.extend(["--attempts-max", "12"]);
    }
    let args = args.as_slice();
    let env = [("AUXETIC_TEST_STAGE_DELAY_MS", "250".to_string())];
    let mut server = Server::start_in(dir.path(), args, &env);
    let job = submit_dome(&server.client).await;
    let mut last_seq = None;
    for (n, stage) in stage_names().into_iter().enumerate() {
        let attempt = n as u32 + 1;
        let mut stream = std::pin::pin!(server.client.events(job.id, last_seq).await.unwrap());
        // This attempt's events: its `running` status first, then its stages.
        loop {
            match next_event(&mut stream).await {
                Some(JobEvent::Status { data, .. })
                    if data.status == JobStatus::Running && data.attempt == attempt =>
                {
                    break;
                }
                Some(JobEvent::Done(job)) => panic!("attempt {attempt}: ended {job:?}"),
                Some(_) => {}
                None => panic!("attempt {attempt}: the stream ended"),
            }
        }
        last_seq = Some(until_stage(&mut stream, stage).await);
        match stop {
            Stop::Term => {
                server.process.send_sigterm();
                let status = tokio::task::block_in_place(|| {
                    server.process.exit_status_within(Duration::from_secs(30))
                })
                .expect("SIGTERM with no grace stops the process");
                assert!(status.success(), "stopped in {stage}: {status:?}");
            }
            Stop::Kill => server.process.kill(),
        }
        server = Server::start_in(dir.path(), args, &env);
    }
    let mut stream = std::pin::pin!(server.client.events(job.id, None).await.unwrap());
    let mut statuses = Vec::new();
    let done = loop {
        match next_event(&mut stream).await {
            Some(JobEvent::Status { data, .. }) => statuses.push((data.status, data.attempt)),
            Some(JobEvent::Done(job)) => break *job,
            Some(_) => {}
            None => panic!("the stream ended without `done`"),
        }
    };
    assert_eq!(done.status, JobStatus::Succeeded, "{stop:?}: {done:?}");
    assert_eq!(done.attempt, 11, "{stop:?}");
    assert!(!done.artifacts.is_empty());
    for a in &done.artifacts {
        let bytes = server.client.artifact(job.id, &a.name).await.unwrap().bytes;
        assert_eq!(bytes.len() as u64, a.size_bytes, "{}", a.name);
    }
    // SIGTERM hands every attempt back (`queued`); after SIGKILL the next process claims the
    // expired lease directly.
    let mut expected = vec![(JobStatus::Queued, 0)];
    for attempt in 1..=10 {
        expected.push((JobStatus::Running, attempt));
        if stop == Stop::Term {
            expected.push((JobStatus::Queued, attempt));
        }
    }
    expected.extend([(JobStatus::Running, 11), (JobStatus::Succeeded, 11)]);
    assert_eq!(statuses, expected, "{stop:?}");
}

/// How long the drain test gives a load balancer after SIGTERM.
const DRAIN: Duration = Duration::from_millis(1500);

/// SIGTERM to a process with no job running: for the drain window its API answers, with
/// `/readyz` at 503, and only then does the process close its listener and exit.
async fn an_idle_process_drains_before_it_closes(workers: &str) {
    let drain_s = DRAIN.as_secs_f64().to_string();
    let mut server = Server::start(
        &["--workers", workers],
        &[("AUXETIC_SHUTDOWN_DRAIN_S", drain_s)],
    );
    let http = reqwest::Client::new();
    let readyz = format!("{}/readyz", server.base_url);
    assert_eq!(http.get(&readyz).send().await.unwrap().status(), 200);

    server.process.send_sigterm();
    let signalled = Instant::now();
    // The signal is handled within milliseconds; from then on `/readyz` says 503.
    let answer = loop {
        let answer = http.get(&readyz).send().await.expect("the API answers");
        if answer.status() != 200 {
            break answer;
        }
        assert!(
            signalled.elapsed() < DRAIN / 2,
            "/readyz still 200 after {:?}",
            signalled.elapsed()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(answer.status(), 503);
    let problem: api::Problem = answer.json().await.unwrap();
    assert_eq!(problem.code, "shutting_down");
    // Requests are still served meanwhile: the jobs list of the key's tenant.
    e2e::assert_no_jobs(&server.client).await;
    assert!(
        signalled.elapsed() < DRAIN,
        "these answers came inside the window ({:?})",
        signalled.elapsed()
    );

    let status =
        tokio::task::block_in_place(|| server.process.exit_status_within(Duration::from_secs(30)))
            .expect("the process exits after the drain window");
    let closed = signalled.elapsed();
    assert!(status.success(), "{status:?}");
    assert!(
        closed >= DRAIN,
        "closed {closed:?} after SIGTERM, inside the window"
    );
    assert!(
        http.get(&readyz).send().await.is_err(),
        "the listener is closed"
    );
    eprintln!(
        "idle process with {workers} workers: exited {} ms after SIGTERM (drain window {} ms)",
        closed.as_millis(),
        DRAIN.as_millis()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_idle_process_drains_before_it_closes_with_workers() {
    an_idle_process_drains_before_it_closes("1").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_api_only_process_drains_before_it_closes() {
    an_idle_process_drains_before_it_closes("0").await;
}

both_databases! {
    cancel_in_every_stage => cancel_in_every_stage();
    cancel_inside_a_long_simulation => cancel_inside_a_long_simulation();
    sigterm_during_simulate_hands_the_job_back => sigterm_during_simulate_hands_the_job_back();
    sigterm_in_every_stage_hands_the_job_back => stop_in_every_stage(Stop::Term);
    sigkill_in_every_stage_loses_no_job => stop_in_every_stage(Stop::Kill);
}
