//! End-to-end tests: the real `auxetic` binary on a random port, driven over HTTP with the `api`
//! client.

use std::collections::BTreeSet;
use std::time::Duration;

use api::{ClientError, DesignParams, JobEvent, JobStatus, SubmitOptions};
use e2e::{Server, dome_obj, hemisphere_obj, small_params, sphere_obj, submit_dome};
use futures::StreamExt;
use sha2::{Digest, Sha256};

fn problem(e: ClientError) -> api::Problem {
    match e {
        ClientError::Problem(p) => *p,
        other => panic!("expected a problem document, got {other:?}"),
    }
}

/// Collects every event of a job until `done`.
async fn all_events(
    client: &api::Client,
    id: uuid::Uuid,
    after: Option<u64>,
) -> (Vec<JobEvent>, api::Job) {
    let mut stream = std::pin::pin!(client.events(id, after).await.unwrap());
    let mut events = Vec::new();
    while let Some(e) = tokio::time::timeout(Duration::from_secs(120), stream.next())
        .await
        .expect("event stream stalled")
    {
        match e.unwrap() {
            JobEvent::Done(job) => return (events, *job),
            other => events.push(other),
        }
    }
    panic!("the stream ended without `done`");
}

/// Waits for job `id` to succeed and returns its `report.json`.
async fn succeeded_report(client: &api::Client, id: uuid::Uuid) -> serde_json::Value {
    let (_, done) = all_events(client, id, None).await;
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
    serde_json::from_slice(&client.artifact(id, "report.json").await.unwrap().bytes).unwrap()
}

fn seq_of(e: &JobEvent) -> u64 {
    match e {
        JobEvent::Status { seq, .. } | JobEvent::Progress { seq, .. } => *seq,
        JobEvent::Done(_) | JobEvent::Reconnect(_) => u64::MAX,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_stream_and_download_every_artifact() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let job = submit_dome(client).await;
    assert_eq!(job.status, JobStatus::Queued);
    assert_eq!(job.params.triangles_target, Some(200));

    let (events, done) = all_events(client, job.id, None).await;
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
    let seqs: Vec<u64> = events.iter().map(seq_of).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "sequence ids are contiguous: {seqs:?}"
    );
    let statuses: Vec<JobStatus> = events
        .iter()
        .filter_map(|e| {
            if let JobEvent::Status { data, .. } = e {
                Some(data.status)
            } else {
                None
            }
        })
        .collect();
    assert_eq!(
        statuses,
        vec![JobStatus::Queued, JobStatus::Running, JobStatus::Succeeded]
    );

    // Resuming after any id gives exactly the rest.
    let middle = seqs[seqs.len() / 2];
    let (rest, _) = all_events(client, job.id, Some(middle)).await;
    assert_eq!(
        rest.iter().map(seq_of).collect::<Vec<_>>(),
        seqs.iter()
            .copied()
            .filter(|s| *s > middle)
            .collect::<Vec<_>>()
    );

    let fetched = client.job(job.id).await.unwrap();
    assert_eq!(fetched, done);
    assert_eq!(
        done.progress, None,
        "a finished job shows no stale progress"
    );
    let names: BTreeSet<&str> = done.artifacts.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(
        names.len(),
        done.artifacts.len(),
        "artifact names are unique"
    );
    let http = reqwest::Client::new();
    for artifact in &done.artifacts {
        let download = client.artifact(job.id, &artifact.name).await.unwrap();
        assert_eq!(download.bytes.len() as u64, artifact.size_bytes);
        assert_eq!(
            hex::encode(Sha256::digest(&download.bytes)),
            artifact.sha256
        );
        assert_eq!(download.media_type, artifact.media_type);
        let etag = download.etag.expect("artifacts carry an ETag");
        let again = http
            .get(format!("{}{}", server.base_url, artifact.href))
            .bearer_auth(&server.key)
            .header("if-none-match", &etag)
            .send()
            .await
            .unwrap();
        assert_eq!(again.status(), reqwest::StatusCode::NOT_MODIFIED);
    }
    let missing = problem(
        client
            .artifact(job.id, "no-such-file.bin")
            .await
            .unwrap_err(),
    );
    assert_eq!(missing.status, 404);

    let page = client
        .list_jobs(Some(JobStatus::Succeeded), Some(10), None)
        .await
        .unwrap();
    assert_eq!(
        page.jobs,
        vec![done.clone()],
        "the list shows the job as it is"
    );

    client.delete(job.id).await.unwrap();
    assert_eq!(problem(client.job(job.id).await.unwrap_err()).status, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_answer_problem_json_and_never_become_jobs() {
    let server = Server::start(
        &["--triangles-max", "5000", "--mesh-bytes-max", "100000"],
        &[],
    );
    let client = &server.client;
    // Wrong parameters, named by field. Sent raw so that unknown fields reach the server. The
    // synchronous analysis has the same limits and answers the same errors as a submission.
    let http = reqwest::Client::new();
    let post = |endpoint: &'static str, params: &'static str, mesh: Vec<u8>| {
        let form = reqwest::multipart::Form::new()
            .part(
                "mesh",
                reqwest::multipart::Part::bytes(mesh).file_name("dome.obj"),
            )
            .part(
                "params",
                reqwest::multipart::Part::bytes(params.as_bytes().to_vec()),
            );
        http.post(format!("{}{endpoint}", server.base_url))
            .bearer_auth(&server.key)
            .multipart(form)
            .send()
    };
    for endpoint in ["/v1/jobs", "/v1/analyses"] {
        for (params, mesh, field, status) in [
            (
                r#"{"triangle_target": 200}"#,
                dome_obj(),
                "triangle_target",
                422,
            ),
            (
                r#"{"fabrication": {"kerf": 1}}"#,
                dome_obj(),
                "fabrication.kerf",
                422,
            ),
            (
                r#"{"scale_ratio_max": 2.5}"#,
                dome_obj(),
                "scale_ratio_max",
                422,
            ),
            (
                r#"{"triangles_target": 900000}"#,
                dome_obj(),
                "triangles_target",
                422,
            ),
            (r#"{"pre_open": "half"}"#, dome_obj(), "pre_open", 422),
            (
                r#"{"solver": {"refine_rounds_max": 21}}"#,
                dome_obj(),
                "solver.refine_rounds_max",
                422,
            ),
            (
                r#"{"cones": [{"position_mm": [0, 0, 15], "angle_deg": 180}]}"#,
                dome_obj(),
                "cones",
                422,
            ),
            (r#"{"cones": "automatic"}"#, dome_obj(), "cones", 422),
            (
                r#"{"cones": [{"position_mm": [0, 0], "angle_deg": 300}]}"#,
                dome_obj(),
                "cones",
                422,
            ),
            // Nearest to a rim vertex: refused at submission, before any worker snaps it.
            (
                r#"{"cones": [{"position_mm": [50, 0, 0], "angle_deg": 300}]}"#,
                dome_obj(),
                "cones",
                422,
            ),
            // On a closed surface the defects must sum to 720 degrees: two cones give 120.
            (
                r#"{"cones": [{"position_mm": [0, 0, 40], "angle_deg": 300}, {"position_mm": [0, 0, -40], "angle_deg": 300}]}"#,
                sphere_obj(),
                "cones",
                422,
            ),
            (r#"{"scale": 1e308}"#, dome_obj(), "scale", 422),
            (r#"{"scale": 1e-300}"#, dome_obj(), "scale", 422),
            ("[2000, 0.5]", dome_obj(), "params", 422),
            (r#"{"triangles_target": 2000"#, dome_obj(), "params", 422),
            ("{}", b"v 0 0 0\nf 1 1 1\n".to_vec(), "mesh", 422),
        ] {
            let response = post(endpoint, params, mesh).await.unwrap();
            assert_eq!(response.status().as_u16(), status, "{endpoint} {params}");
            assert_eq!(
                response.headers()["content-type"],
                "application/problem+json"
            );
            let p: api::Problem = response.json().await.unwrap();
            assert_eq!(
                p.field.as_deref(),
                Some(field),
                "{endpoint} {params}: {p:?}"
            );
            assert!(!p.code.is_empty());
        }
        // A dome cannot hang under gravity: refused at submission, not on a worker.
        let bulging_up = post(endpoint, r#"{"deployment": "gravity"}"#, dome_obj())
            .await
            .unwrap();
        assert_eq!(bulging_up.status().as_u16(), 422, "{endpoint}");
        let p: api::Problem = bulging_up.json().await.unwrap();
        assert_eq!(p.code, "not_hanging", "{endpoint}: {p:?}");
        assert_eq!(p.field.as_deref(), Some("mesh"));

        // Parameters that are not a JSON object say so, not "?" or "[0]".
        let array: api::Problem = post(endpoint, "[1]", dome_obj())
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert!(
            array
                .detail
                .as_deref()
                .is_some_and(|d| d.contains("params` is not a JSON object")),
            "{endpoint}: {array:?}"
        );

        // A finite but overflowing coordinate is named as such, with its vertex.
        let mut mesh = solver::corpus::paraboloid_dome(50.0, 15.0, 8);
        mesh.positions[7].x = 1e308;
        let huge = solver::input::formats::obj_bytes(&mesh.positions, &mesh.faces);
        let overflow: api::Problem = post(endpoint, "{}", huge)
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(
            overflow.code, "coordinate_overflow",
            "{endpoint}: {overflow:?}"
        );
        assert_eq!(overflow.field.as_deref(), Some("mesh"));
        assert!(
            overflow
                .detail
                .as_deref()
                .is_some_and(|d| d.contains("vertex 7")),
            "{overflow:?}"
        );

        // A repeated part is refused and named, whichever part it is.
        for twice in ["mesh", "params"] {
            let mut form = reqwest::multipart::Form::new()
                .part(
                    "mesh",
                    reqwest::multipart::Part::bytes(dome_obj()).file_name("dome.obj"),
                )
                .text("params", "{}");
            form = if twice == "mesh" {
                form.part(
                    "mesh",
                    reqwest::multipart::Part::bytes(dome_obj()).file_name("dome.obj"),
                )
            } else {
                form.text("params", r#"{"triangles_target": 100}"#)
            };
            let r = http
                .post(format!("{}{endpoint}", server.base_url))
                .bearer_auth(&server.key)
                .multipart(form)
                .send()
                .await
                .unwrap();
            assert_eq!(r.status().as_u16(), 422, "{endpoint} {twice}");
            let p: api::Problem = r.json().await.unwrap();
            assert_eq!(p.code, "duplicate_part", "{endpoint}: {p:?}");
            assert_eq!(p.field.as_deref(), Some(twice));
        }

        let big = post(endpoint, "{}", vec![b'#'; 200_000]).await.unwrap();
        assert_eq!(big.status().as_u16(), 413, "{endpoint}");
        assert_eq!(big.headers()["content-type"], "application/problem+json");

        let no_mesh = http
            .post(format!("{}{endpoint}", server.base_url))
            .bearer_auth(&server.key)
            .multipart(reqwest::multipart::Form::new().text("params", "{}"))
            .send()
            .await
            .unwrap();
        assert_eq!(no_mesh.status().as_u16(), 422, "{endpoint}");
        let not_multipart = http
            .post(format!("{}{endpoint}", server.base_url))
            .bearer_auth(&server.key)
            .body("{}")
            .send()
            .await
            .unwrap();
        assert_eq!(not_multipart.status().as_u16(), 415, "{endpoint}");
        assert_eq!(
            not_multipart.headers()["content-type"],
            "application/problem+json"
        );
        let anonymous = http
            .post(format!("{}{endpoint}", server.base_url))
            .multipart(reqwest::multipart::Form::new().text("params", "{}"))
            .send()
            .await
            .unwrap();
        assert_eq!(anonymous.status().as_u16(), 401, "{endpoint}");
    }

    // Routing and method errors are problem documents too.
    for (method, path, status) in [
        (reqwest::Method::GET, "/nope", 404),
        (reqwest::Method::PUT, "/v1/jobs", 405),
        (reqwest::Method::GET, "/v1/jobs/not-a-uuid", 404),
    ] {
        let r = http
            .request(method, format!("{}{}", server.base_url, path))
            .bearer_auth(&server.key)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{path}");
        assert_eq!(
            r.headers()["content-type"],
            "application/problem+json",
            "{path}"
        );
        let p: api::Problem = r.json().await.unwrap();
        assert_eq!(p.status, status);
    }
    let page = client.list_jobs(None, None, None).await.unwrap();
    assert!(
        page.jobs.is_empty(),
        "no rejected request became a job: {page:?}"
    );
    let bad_query = problem(client.list_jobs(None, Some(1000), None).await.unwrap_err());
    assert_eq!(bad_query.field.as_deref(), Some("page_size"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idempotent_resubmission_answers_the_same_job() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let options = SubmitOptions {
        idempotency_key: Some("order-17".into()),
        webhook_url: None,
    };
    let first = client
        .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
        .await
        .unwrap();
    let second = client
        .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
        .await
        .unwrap();
    assert_eq!(first.id, second.id);
    let other = DesignParams {
        triangles_target: Some(300),
        ..DesignParams::default()
    };
    let mismatch = problem(
        client
            .submit(dome_obj(), "dome.obj", Some(&other), &options)
            .await
            .unwrap_err(),
    );
    assert_eq!(mismatch.status, 422);
    assert_eq!(mismatch.code, "idempotency_key_reused");
    assert_eq!(
        client.list_jobs(None, None, None).await.unwrap().jobs.len(),
        1
    );
    client.wait(first.id).await.unwrap();
}

/// A 3 mm by 18 mm coronary stent, gently curved and tapering to 2.7 mm.
const STENT: &str = r#"{"centreline_mm": [[0, 0, 0], [0.5, 0, 6], [1.5, 0, 12], [3, 0, 17.5]],
    "radius_mm": [1.5, 1.45, 1.4, 1.35]}"#;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stent_description_ends_in_a_succeeded_job_with_every_artifact() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let params = DesignParams {
        triangles_target: Some(400),
        ..DesignParams::default()
    };
    let job = client
        .submit_tube(
            STENT.as_bytes().to_vec(),
            Some(&params),
            &SubmitOptions::default(),
        )
        .await
        .unwrap();
    let (_, done) = all_events(client, job.id, None).await;
    assert_eq!(done.status, JobStatus::Succeeded, "{done:?}");
    let names: BTreeSet<&str> = done.artifacts.iter().map(|a| a.name.as_str()).collect();
    for name in solver::pipeline::DESIGN_ARTIFACTS
        .iter()
        .chain(&solver::pipeline::TUBE_ARTIFACTS)
    {
        assert!(names.contains(name), "{name} not in {names:?}");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&client.artifact(job.id, "report.json").await.unwrap().bytes)
            .unwrap();
    let tube = &report["tube"];
    for key in [
        "chirality",
        "period_mm",
        "rolled_diameter_mm",
        "rolled_length_mm",
        "deployed_diameter_min_mm",
        "deployed_diameter_max_mm",
        "expansion_ratio_min",
        "triangle_count",
    ] {
        assert!(!tube[key].is_null(), "tube.{key} missing: {tube}");
    }
    let linkage: serde_json::Value =
        serde_json::from_slice(&client.artifact(job.id, "linkage.json").await.unwrap().bytes)
            .unwrap();
    assert!(!linkage["seams"].as_array().unwrap().is_empty());

    // Refused before queuing, with the check's own code: a kinked centreline, a mesh beside a
    // tube.
    let kinked =
        br#"{"centreline_mm": [[0, 0, 0], [0, 0, 10], [10, 0, 10]], "radius_mm": [1.5, 1.5, 1.5]}"#;
    let p = problem(
        client
            .submit_tube(kinked.to_vec(), None, &SubmitOptions::default())
            .await
            .unwrap_err(),
    );
    assert_eq!(
        (p.status, p.code.as_str()),
        (422, "tube_bend_too_sharp"),
        "{p:?}"
    );
    assert_eq!(p.field.as_deref(), Some("tube"));
    let form = reqwest::multipart::Form::new()
        .part(
            "mesh",
            reqwest::multipart::Part::bytes(dome_obj()).file_name("dome.obj"),
        )
        .part("tube", reqwest::multipart::Part::text(STENT));
    let answer = reqwest::Client::new()
        .post(format!("{}/v1/jobs", server.base_url))
        .bearer_auth(&server.key)
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(answer.status(), reqwest::StatusCode::UNPROCESSABLE_ENTITY);
    let jobs = client.list_jobs(None, None, None).await.unwrap().jobs;
    assert_eq!(jobs.len(), 1, "only the stent became a job");

    // The document names the part and its checks.
    let doc: serde_json::Value = reqwest::get(format!("{}/openapi.json", server.base_url))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let tube_part = &doc["components"]["schemas"]["JobSubmission"]["properties"]["tube"];
    let description = tube_part["description"].as_str().unwrap_or_default();
    assert!(description.contains("tube_bend_too_sharp"), "{tube_part}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_infeasible_surface_fails_with_its_analysis() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let job = client
        .submit(
            hemisphere_obj(),
            "hemisphere.obj",
            Some(&small_params()),
            &SubmitOptions::default(),
        )
        .await
        .unwrap();
    let (_, done) = all_events(client, job.id, None).await;
    assert_eq!(done.status, JobStatus::Failed, "{done:?}");
    assert!(done.artifacts.is_empty());
    let error = done.error.expect("a failed job says why");
    assert_eq!(error.code, "infeasible_surface");
    let report = error.report.expect("the analysis comes with the failure");
    assert_eq!(report["feasible"], false);
    let ratio = report["scale_ratio"].as_f64().unwrap();
    // The hemisphere's stereographic scale ratio is exactly 2 in the limit.
    assert!(
        (ratio - 2.0).abs() < 0.1 && ratio > 1.8,
        "scale ratio {ratio}"
    );
    assert!(error.message.contains("scale ratio"), "{}", error.message);
}

/// The infeasible hemisphere above designs with a 300 degree cone at its pole: the cone
/// travels in the job's parameters and comes back snapped in the report.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_hemisphere_designs_with_a_cone_at_its_pole() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let params = api::DesignParams {
        cones: Some(api::Cones::Listed(vec![api::Cone {
            position_mm: vec![0.0, 0.0, 41.0],
            angle_deg: 300.0,
        }])),
        ..small_params()
    };
    let job = client
        .submit(
            hemisphere_obj(),
            "hemisphere.obj",
            Some(&params),
            &SubmitOptions::default(),
        )
        .await
        .unwrap();
    assert!(
        matches!(&job.params.cones, Some(api::Cones::Listed(c)) if c.len() == 1),
        "{:?}",
        job.params.cones
    );
    let report = succeeded_report(client, job.id).await;
    let cone = &report["cones"]["cones"][0];
    assert_eq!(cone["angle_deg"], 300.0, "{}", report["cones"]);
    assert_eq!(cone["position_mm"][2], 40.0, "{cone}");
    assert_eq!(
        report["cone_lattice"]["cone_degrees"],
        serde_json::json!([5])
    );
    let ratio = report["scale_ratio"].as_f64().unwrap();
    assert!(ratio < 1.6, "{ratio}");
    // "auto" finds the pole itself; an unknown word names the field.
    let auto = api::DesignParams {
        cones: Some(api::Cones::Automatic(api::AutomaticCones::Auto)),
        ..small_params()
    };
    let analysis = client
        .analyze(hemisphere_obj(), "hemisphere.obj", Some(&auto))
        .await
        .unwrap();
    assert!(analysis.feasible, "{}", analysis.summary);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_reaches_a_running_job() {
    let server = Server::start(&[], &[("AUXETIC_TEST_STAGE_DELAY_MS", "300".into())]);
    let client = &server.client;
    let job = submit_dome(client).await;
    let mut stream = std::pin::pin!(client.events(job.id, None).await.unwrap());
    // Wait until the solver reports progress: the job is running on a worker.
    while let Some(e) = stream.next().await {
        if let JobEvent::Progress { .. } = e.unwrap() {
            break;
        }
    }
    let cancelled = client.cancel(job.id).await.unwrap();
    assert!(cancelled.cancel_requested);
    let mut last_status = None;
    while let Some(e) = stream.next().await {
        match e.unwrap() {
            JobEvent::Status { data, .. } => last_status = Some(data.status),
            JobEvent::Done(done) => {
                assert_eq!(done.status, JobStatus::Cancelled);
                assert!(done.artifacts.is_empty());
                break;
            }
            JobEvent::Progress { .. } | JobEvent::Reconnect(_) => {}
        }
    }
    assert_eq!(last_status, Some(JobStatus::Cancelled));
    client.delete(job.id).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tenants_are_isolated_and_keys_required() {
    let server = Server::start(&[], &[]);
    let job = submit_dome(&server.client).await;
    let done = server.client.wait(job.id).await.unwrap();
    assert_eq!(done.status, JobStatus::Succeeded);

    let other = api::Client::new(server.base_url.clone(), Some(server.key_for("other", &[])));
    assert_eq!(problem(other.job(job.id).await.unwrap_err()).status, 404);
    assert_eq!(problem(other.cancel(job.id).await.unwrap_err()).status, 404);
    assert_eq!(problem(other.delete(job.id).await.unwrap_err()).status, 404);
    assert_eq!(
        problem(other.events(job.id, None).await.err().unwrap()).status,
        404
    );
    for a in &done.artifacts {
        assert_eq!(
            problem(other.artifact(job.id, &a.name).await.unwrap_err()).status,
            404
        );
    }
    assert!(
        other
            .list_jobs(None, None, None)
            .await
            .unwrap()
            .jobs
            .is_empty()
    );

    let anonymous = api::Client::new(server.base_url.clone(), None);
    let p = problem(anonymous.job(job.id).await.unwrap_err());
    assert_eq!((p.status, p.code.as_str()), (401, "unauthorized"));
    let wrong = api::Client::new(server.base_url.clone(), Some("ak_wrong".into()));
    assert_eq!(
        problem(wrong.list_jobs(None, None, None).await.unwrap_err()).status,
        401
    );
    assert_eq!(
        server.client.job(job.id).await.unwrap().id,
        job.id,
        "the owner still sees it"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_openapi_and_metrics_answer() {
    let server = Server::start(
        &["--metrics-addr", "127.0.0.1:0", "--triangles-max", "5000"],
        &[],
    );
    let http = reqwest::Client::new();
    for path in ["/livez", "/readyz"] {
        assert_eq!(
            http.get(format!("{}{}", server.base_url, path))
                .send()
                .await
                .unwrap()
                .status(),
            200,
            "{path}"
        );
    }
    let doc: serde_json::Value = http
        .get(format!("{}/openapi.json", server.base_url))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    for path in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/events",
        "/v1/jobs/{id}/artifacts/{name}",
        "/v1/jobs/{id}/cancel",
    ] {
        assert!(doc["paths"][path].is_object(), "{path} is documented");
    }
    let triangles = &doc["components"]["schemas"]["DesignParams"]["properties"]["triangles_target"];
    assert!(triangles["default"].is_number());
    assert_eq!(
        triangles["maximum"], 5000,
        "the document states this server's limit"
    );
    // The artifact media types and the event stream's payload are described, not bare bytes.
    let artifact =
        &doc["paths"]["/v1/jobs/{id}/artifacts/{name}"]["get"]["responses"]["200"]["content"];
    for media in [
        "image/svg+xml",
        "application/dxf",
        "model/gltf-binary",
        "model/obj",
        "application/json",
    ] {
        assert!(artifact[media].is_object(), "{media}: {artifact}");
    }
    let events = &doc["paths"]["/v1/jobs/{id}/events"]["get"]["responses"]["200"]["content"]["text/event-stream"]
        ["schema"];
    assert_eq!(
        events["$ref"], "#/components/schemas/JobStreamEvent",
        "{events}"
    );
    assert!(doc["components"]["schemas"]["JobStreamEventData"].is_object());
    // Every field of an event is text on the wire; the JSON in `data` has its own schema.
    let event = &doc["components"]["schemas"]["JobStreamEvent"]["properties"];
    assert!(
        event["id"]["type"].to_string().contains("string"),
        "{event}"
    );
    assert_eq!(event["data"]["type"], "string", "{event}");
    assert_eq!(event["data"]["contentMediaType"], "application/json");
    assert_eq!(
        event["data"]["contentSchema"]["$ref"],
        "#/components/schemas/JobStreamEventData"
    );
    assert!(
        doc["paths"]["/metrics"].is_null(),
        "metrics are not on the API"
    );

    // The limit the document states is the one the server enforces.
    let client = &server.client;
    let submit = |n: u64| {
        let params = DesignParams {
            triangles_target: Some(n),
            ..DesignParams::default()
        };
        async move {
            client
                .submit(
                    dome_obj(),
                    "dome.obj",
                    Some(&params),
                    &SubmitOptions::default(),
                )
                .await
        }
    };
    assert_eq!(
        problem(submit(5001).await.unwrap_err()).field.as_deref(),
        Some("triangles_target")
    );
    let job = submit(5000).await.unwrap();
    server.client.cancel(job.id).await.unwrap();
    let small = submit_dome(&server.client).await;
    let small = server.client.wait(small.id).await.unwrap();
    assert_eq!(small.status, JobStatus::Succeeded, "{small:?}");

    // /metrics is not on the API's listener, only on its own.
    let on_api = http
        .get(format!("{}/metrics", server.base_url))
        .send()
        .await
        .unwrap();
    assert_eq!(on_api.status(), 404);
    let metrics_url = server.process.metrics_url().expect("a metrics listener");
    let metrics = http
        .get(&metrics_url)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for line in [
        "# TYPE auxetic_http_requests_total counter",
        "# TYPE auxetic_http_request_duration_seconds histogram",
        "# TYPE auxetic_queue_depth gauge",
        "auxetic_jobs{status=\"queued\"}",
        "auxetic_jobs_submitted_total 2",
        "auxetic_jobs_rejected_total 1",
        "auxetic_attempt_duration_seconds_count{outcome=\"succeeded\"} 1",
    ] {
        assert!(metrics.contains(line), "{line} in\n{metrics}");
    }
    assert!(
        metrics.contains(
            "auxetic_http_request_duration_seconds_count{method=\"POST\",route=\"/v1/jobs\",status=\"202\"} 2"
        ),
        "{metrics}"
    );
    // Every stage of the finished job was timed once, by the solver's clocks (the cancelled
    // job has no report, so no stage times).
    for stage in [
        "orient",
        "flatten",
        "optimize_3d",
        "optimize_2d",
        "simulate",
        "export",
    ] {
        let prefix = format!("auxetic_job_stage_duration_seconds_count{{stage=\"{stage}\"}} ");
        let count: u64 = metrics
            .lines()
            .find_map(|l| l.strip_prefix(prefix.as_str()))
            .unwrap_or_else(|| panic!("{prefix} in\n{metrics}"))
            .parse()
            .unwrap();
        assert_eq!(count, 1, "{stage}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn initial_key_file_is_private_and_restart_keeps_it() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let mut first = Server::start_in(dir.path(), &[], &[]);
    let path = dir.path().join("initial-api-key");
    let from_file = std::fs::read_to_string(&path).unwrap();
    assert_eq!(from_file.trim(), first.key);
    assert_eq!(
        std::fs::metadata(&path).unwrap().permissions().mode() & 0o777,
        0o600
    );
    assert!(
        first.process.terminate().success(),
        "SIGTERM stops the server cleanly"
    );
    // A second start on the same data prints no new key and the old one still works.
    let process = e2e::Process::start(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            dir.path().to_str().unwrap(),
        ],
        &e2e::fast_env(),
    );
    let url = process.base_url();
    assert!(
        process
            .lines
            .lock()
            .unwrap()
            .iter()
            .all(|l| !l.starts_with("AUXETIC_API_KEY="))
    );
    let client = api::Client::new(url, Some(first.key.clone()));
    e2e::assert_no_jobs(&client).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_analysis_answers_the_verdict_with_its_per_vertex_fields() {
    let server = Server::start(&["--workers", "0"], &[]);
    let client = &server.client;
    let dome = client.analyze(dome_obj(), "dome.obj", None).await.unwrap();
    assert!(dome.feasible, "{}", dome.summary);
    assert!(dome.summary.contains("verdict: feasible"));
    let s = &dome.surface;
    let n = s.positions_mm.len();
    assert_eq!(dome.report["input"]["vertices"], n);
    assert_eq!(s.log_scale.len(), n);
    assert_eq!(s.mean_curvature_per_mm.len(), n);
    assert!(s.faces.iter().flatten().all(|&v| (v as usize) < n));
    let (lo, hi) = s
        .log_scale
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &u| {
            (lo.min(u), hi.max(u))
        });
    let ratio = dome.report["scale_ratio"].as_f64().unwrap();
    assert!(((hi - lo).exp() - ratio).abs() < 1e-9 * ratio);
    assert!(s.repaired_vertices.is_empty());
    assert!(s.mean_curvature_per_mm.iter().flatten().all(|&h| h > 0.0));
    // Nothing is stored: an analysis is not a job.
    e2e::assert_no_jobs(client).await;

    // The hemisphere's sheet must grow twice as much at its pole as at its rim: infeasible,
    // answered 200.
    let hemisphere = client
        .analyze(hemisphere_obj(), "hemisphere.obj", None)
        .await
        .unwrap();
    assert!(!hemisphere.feasible);
    assert_eq!(hemisphere.report["scale"]["feasible"], false);
    let ratio = hemisphere.report["scale_ratio"].as_f64().unwrap();
    assert!((ratio - 2.0).abs() < 0.05, "{ratio}");

    let doc: serde_json::Value = reqwest::get(format!("{}/openapi.json", server.base_url))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(doc["paths"]["/v1/analyses"]["post"].is_object());
    assert!(doc["components"]["schemas"]["SurfaceAnalysis"].is_object());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_is_found_by_its_idempotency_key_within_its_tenant() {
    let server = Server::start(&["--workers", "0"], &[]);
    let client = &server.client;
    let options = SubmitOptions {
        idempotency_key: Some("find-me".into()),
        ..SubmitOptions::default()
    };
    let job = client
        .submit(dome_obj(), "dome.obj", Some(&small_params()), &options)
        .await
        .unwrap();
    submit_dome(client).await;
    let found = client.jobs_by_idempotency_key("find-me").await.unwrap();
    assert_eq!(found.jobs.len(), 1);
    assert_eq!(found.jobs[0].id, job.id);
    assert!(found.next_page_token.is_none());
    // An unknown key, and the key seen from another tenant, find nothing.
    let other = api::Client::new(server.base_url.clone(), Some(server.key_for("other", &[])));
    for (client, key) in [(client, "no-such-key"), (&other, "find-me")] {
        let page = client.jobs_by_idempotency_key(key).await.unwrap();
        assert!(page.jobs.is_empty(), "{key}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_workbench_page_and_its_files_are_served_from_the_binary() {
    let server = Server::start(&["--workers", "0"], &[]);
    let http = reqwest::Client::new();
    let get = |path: &str, etag: Option<&str>| {
        let mut r = http.get(format!("{}{path}", server.base_url));
        if let Some(tag) = etag {
            r = r.header("if-none-match", tag);
        }
        r.send()
    };
    let page = get("/", None).await.unwrap();
    assert_eq!(page.status().as_u16(), 200);
    assert!(
        page.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    let csp = page.headers()["content-security-policy"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        csp.contains("default-src 'none'") && csp.contains("connect-src 'self'"),
        "{csp}"
    );
    assert!(page.text().await.unwrap().contains("/web/js/main.js"));

    let module = get("/web/js/main.js", None).await.unwrap();
    assert_eq!(module.status().as_u16(), 200);
    assert!(
        module.headers()["content-type"]
            .to_str()
            .unwrap()
            .contains("javascript")
    );
    let etag = module.headers()["etag"].to_str().unwrap().to_string();
    let again = get("/web/js/main.js", Some(&etag)).await.unwrap();
    assert_eq!(again.status(), reqwest::StatusCode::NOT_MODIFIED);

    // The vendored three.js is served byte for byte as the vendoring script recorded it.
    let sums = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../server/web/vendor/three/SHA256SUMS"
    ))
    .unwrap();
    for line in sums.lines() {
        let (sum, name) = line.split_once("  ").unwrap();
        let body = get(&format!("/web/vendor/three/{name}"), None)
            .await
            .unwrap()
            .bytes()
            .await
            .unwrap();
        assert_eq!(hex::encode(Sha256::digest(&body)), sum, "{name}");
    }

    let missing = get("/web/nope.js", None).await.unwrap();
    assert_eq!(missing.status().as_u16(), 404);
    assert_eq!(
        missing.headers()["content-type"],
        "application/problem+json"
    );
}

/// A closed sphere (no boundary) designs over HTTP: twelve 300 degree cones at the
/// icosahedron's vertices, a closed linkage with no anchors, its deployment check verified.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_closed_sphere_designs_with_twelve_cones() {
    let server = Server::start(&[], &[]);
    let client = &server.client;
    let (corners, _) = solver::corpus::Solid::Icosahedron.vertices_and_faces();
    let params = api::DesignParams {
        cones: Some(api::Cones::Listed(
            corners
                .iter()
                .map(|v| api::Cone {
                    position_mm: (*v * 40.0).to_array().to_vec(),
                    angle_deg: 300.0,
                })
                .collect(),
        )),
        ..small_params()
    };
    let job = client
        .submit(
            sphere_obj(),
            "sphere.obj",
            Some(&params),
            &SubmitOptions::default(),
        )
        .await
        .unwrap();
    let report = succeeded_report(client, job.id).await;
    assert_eq!(
        report["cone_lattice"]["cone_degrees"],
        serde_json::Value::from(vec![5; 12])
    );
    assert_eq!(report["quality"]["anchors"], 0);
    assert_eq!(
        report["simulation"]["verified"], true,
        "{}",
        report["simulation"]
    );
}
