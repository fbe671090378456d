//! Load on the real binary over loopback, bounded in count and time: concurrent submissions, a
//! storm of cancels, and 100 subscribers of one job's event stream. Each test prints its figures
//! (README, "Load and fault suite").

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use api::{JobEvent, JobStatus};
use e2e::{Server, submit_dome};
use futures::StreamExt;

use crate::faults::{cancel_env, database_args, database_name, next_event, until_stage};

/// Milliseconds of a duration, for the printed figures.
fn ms(d: Duration) -> u128 {
    d.as_millis()
}

/// The `q` quantile of sorted durations.
fn quantile(sorted: &[Duration], q: f64) -> Duration {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// 12 submissions at once, then 2000 status reads from 16 connections while
/// they run: every submission is accepted as its own job, no request fails, every job succeeds.
async fn concurrent_submissions_all_succeed(database_url: Option<&str>) {
    const JOBS: usize = 12;
    let mut args = database_args(database_url);
    args.extend(["--workers", "2"]);
    let server = Server::start(&args, &[]);
    let client = &server.client;
    let start = Instant::now();
    let jobs = futures::future::join_all((0..JOBS).map(|_| submit_dome(client))).await;
    let submitted = start.elapsed();
    let ids: BTreeSet<_> = jobs.iter().map(|j| j.id).collect();
    assert_eq!(ids.len(), JOBS, "every submission is its own job");

    let reads = Instant::now();
    let mut latencies: Vec<Duration> = futures::stream::iter((0..2000).map(|i| {
        let id = jobs[i % JOBS].id;
        async move {
            let t = Instant::now();
            client.job(id).await.expect("a status read answers");
            t.elapsed()
        }
    }))
    .buffer_unordered(16)
    .collect()
    .await;
    let reads = reads.elapsed();
    latencies.sort();

    for job in &jobs {
        let done = client.wait(job.id).await.unwrap();
        assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
        assert_eq!(done.attempt, 1);
    }
    let all_done = start.elapsed();
    eprintln!(
        "{JOBS} concurrent submissions ({}): accepted in {} ms, all succeeded after {} ms (2 workers); \
         2000 status reads at 16 connections while they ran: {:.0}/s, p50 {} ms, p99 {} ms",
        database_name(database_url),
        ms(submitted),
        ms(all_done),
        2000.0 / reads.as_secs_f64(),
        ms(quantile(&latencies, 0.5)),
        ms(quantile(&latencies, 0.99)),
    );
}

/// 30 submissions at once against the default limit of 20 active jobs, with no worker to finish
/// any: exactly 20 are accepted and the other 10 answer 429 `too_many_active_jobs`.
async fn thirty_concurrent_submissions_meet_the_limit_of_twenty(database_url: Option<&str>) {
    const SUBMISSIONS: usize = 30;
    const LIMIT: usize = 20;
    let limit = LIMIT.to_string();
    let mut args = database_args(database_url);
    args.extend(["--workers", "0", "--tenant-active-jobs-max", limit.as_str()]);
    let server = Server::start(&args, &[]);
    let client = &server.client;
    let (params, options) = (e2e::small_params(), api::SubmitOptions::default());
    let start = Instant::now();
    let answers = futures::future::join_all(
        (0..SUBMISSIONS)
            .map(|_| client.submit(e2e::dome_obj(), "dome.obj", Some(&params), &options)),
    )
    .await;
    let answered = start.elapsed();
    let mut accepted = BTreeSet::new();
    let mut refused = 0;
    for answer in answers {
        match answer {
            Ok(job) => {
                accepted.insert(job.id);
            }
            Err(e) => {
                let problem = e.problem().unwrap_or_else(|| panic!("{e}"));
                assert_eq!(
                    (problem.status, problem.code.as_str()),
                    (429, "too_many_active_jobs")
                );
                refused += 1;
            }
        }
    }
    assert_eq!((accepted.len(), refused), (LIMIT, SUBMISSIONS - LIMIT));
    let listed: BTreeSet<_> = client
        .list_jobs(None, Some(100), None)
        .await
        .unwrap()
        .jobs
        .iter()
        .map(|j| j.id)
        .collect();
    assert_eq!(
        listed, accepted,
        "the tenant holds exactly the accepted jobs"
    );
    eprintln!(
        "{SUBMISSIONS} concurrent submissions against a limit of {LIMIT} ({}): {} accepted, {refused} refused with 429, all answered in {} ms",
        database_name(database_url),
        accepted.len(),
        ms(answered)
    );
}

/// 16 jobs (4 running, 12 queued), each cancelled twice at once (the queued ones in a first wave): every job ends `cancelled`
/// without artifacts, promptly, and can then be deleted.
async fn a_cancel_storm_cancels_every_job(database_url: Option<&str>) {
    const JOBS: usize = 16;
    const RUNNING: usize = 4;
    let workers = RUNNING.to_string();
    let mut args = database_args(database_url);
    args.extend(["--workers", workers.as_str()]);
    let server = Server::start(&args, &cancel_env("1000"));
    let client = &server.client;
    let mut jobs = Vec::new();
    for _ in 0..JOBS {
        jobs.push(submit_dome(client).await);
    }
    // Wait until the workers hold as many jobs as they can (each one reports its first stage).
    let mut running = BTreeSet::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while running.len() < RUNNING {
        assert!(Instant::now() < deadline, "the workers did not start");
        for job in &jobs {
            if client.job(job.id).await.unwrap().status == JobStatus::Running {
                running.insert(job.id);
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // The queued jobs are cancelled in a first wave and the running ones in a second: were they
    // all cancelled at once, a worker freed by a running job's cancel could take a queued job
    // whose cancel had not arrived yet, and that job would rightly count one attempt.
    let storm = Instant::now();
    let (queued, held): (Vec<_>, Vec<_>) = jobs.iter().partition(|job| !running.contains(&job.id));
    for wave in [queued, held] {
        let answers = futures::future::join_all(
            wave.iter()
                .chain(wave.iter())
                .map(|job| client.cancel(job.id)),
        )
        .await;
        for answer in answers {
            assert!(answer.expect("every cancel answers").cancel_requested);
        }
    }
    let mut slowest = Duration::ZERO;
    for job in &jobs {
        let done = client.wait(job.id).await.unwrap();
        slowest = slowest.max(storm.elapsed());
        assert_eq!(done.status, JobStatus::Cancelled, "{done:?}");
        assert!(done.artifacts.is_empty());
        assert_eq!(
            done.attempt,
            u32::from(running.contains(&job.id)),
            "a queued job is cancelled before any worker takes it"
        );
    }
    assert!(
        slowest < Duration::from_secs(3),
        "the storm took {slowest:?} to end every job"
    );
    for job in &jobs {
        client.delete(job.id).await.unwrap();
    }
    e2e::assert_no_jobs(client).await;
    eprintln!(
        "cancel storm ({}): {} cancels of {JOBS} jobs ({RUNNING} running), every job cancelled {} ms after the storm began",
        database_name(database_url),
        2 * JOBS,
        ms(slowest)
    );
}

/// The events of one stream as (id, kind, data) until `done`.
async fn recorded_stream(client: api::Client, id: uuid::Uuid) -> Vec<String> {
    let mut stream = std::pin::pin!(client.events(id, None).await.unwrap());
    let mut seen = Vec::new();
    loop {
        match next_event(&mut stream).await {
            Some(JobEvent::Done(job)) => {
                assert_eq!(job.status, JobStatus::Succeeded, "{job:?}");
                seen.push(format!("done {}", job.status.name()));
                return seen;
            }
            Some(JobEvent::Status { seq, data }) => seen.push(format!("{seq} status {data:?}")),
            Some(JobEvent::Progress { seq, data }) => seen.push(format!("{seq} progress {data:?}")),
            Some(JobEvent::Reconnect(r)) => panic!("unexpected {r:?}"),
            None => panic!("the stream ended without `done`"),
        }
    }
}

/// 100 subscribers of one running job each receive the same whole stream, in order.
async fn a_hundred_subscribers_receive_the_same_stream(database_url: Option<&str>) {
    const SUBSCRIBERS: usize = 100;
    let server = Server::start(
        &database_args(database_url),
        &[("AUXETIC_TEST_STAGE_DELAY_MS", "100".into())],
    );
    let client = &server.client;
    let job = submit_dome(client).await;
    let start = Instant::now();
    let first = {
        let mut stream = std::pin::pin!(client.events(job.id, None).await.unwrap());
        until_stage(&mut stream, "read").await;
        start.elapsed()
    };
    let streams = futures::future::join_all(
        (0..SUBSCRIBERS).map(|_| tokio::spawn(recorded_stream(client.clone(), job.id))),
    )
    .await;
    let elapsed = start.elapsed();
    let streams: Vec<Vec<String>> = streams.into_iter().map(|s| s.unwrap()).collect();
    let reference = &streams[0];
    assert!(reference.len() > 10, "{reference:?}");
    for (n, s) in streams.iter().enumerate() {
        assert_eq!(s, reference, "subscriber {n} saw another stream");
    }
    eprintln!(
        "{SUBSCRIBERS} subscribers of one job ({}), joined while it ran ({} ms in): each received the same {} events; the last `done` {} ms after submission",
        database_name(database_url),
        ms(first),
        reference.len(),
        ms(elapsed)
    );
}

both_databases! {
    concurrent_submissions_all_succeed => concurrent_submissions_all_succeed();
    thirty_concurrent_submissions_meet_the_limit_of_twenty => thirty_concurrent_submissions_meet_the_limit_of_twenty();
    a_cancel_storm_cancels_every_job => a_cancel_storm_cancels_every_job();
    a_hundred_subscribers_receive_the_same_stream => a_hundred_subscribers_receive_the_same_stream();
}
