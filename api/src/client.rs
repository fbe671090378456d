//! A typed `reqwest` client for the `/v1` API, used by the end-to-end tests and offered to integrators.

use bytes::Bytes;
use futures::{Stream, StreamExt};
use uuid::Uuid;

use crate::{
    DesignParams, Job, JobEvent, JobPage, JobStatus, PROBLEM_MEDIA_TYPE, Problem, Progress,
    ReconnectEvent, StatusEvent, SurfaceAnalysis,
};

/// What can go wrong talking to the service.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("HTTP request failed: {0}")]
    Http(#[from] reqwest::Error),
    /// The server answered with a problem document.
    #[error("server answered {}: {} ({})", .0.status, .0.title, .0.code)]
    Problem(Box<Problem>),
    /// The server answered something that is neither the expected body nor a problem document.
    #[error("unexpected answer {status}: {body}")]
    Unexpected { status: u16, body: String },
    #[error("could not decode the server's answer: {0}")]
    Decode(#[from] serde_json::Error),
}

impl ClientError {
    /// The problem document, when the server sent one.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            ClientError::Problem(p) => Some(p),
            _ => None,
        }
    }
}

/// Optional parts of a submission.
#[derive(Clone, Debug, Default)]
pub struct SubmitOptions {
    pub idempotency_key: Option<String>,
    pub webhook_url: Option<String>,
}

/// A downloaded artifact.
#[derive(Clone, Debug)]
pub struct Download {
    pub bytes: Bytes,
    pub media_type: String,
    pub etag: Option<String>,
}

/// The multipart body of a mesh and its optional parameters.
fn mesh_form(
    mesh: Vec<u8>,
    file_name: &str,
    params: Option<&DesignParams>,
) -> Result<reqwest::multipart::Form, ClientError> {
    let part = reqwest::multipart::Part::bytes(mesh).file_name(file_name.to_string());
    input_form("mesh", part, params)
}

/// The form of a tube description (`tube` part, `application/json`) and its parameters.
fn tube_form(
    tube: Vec<u8>,
    params: Option<&DesignParams>,
) -> Result<reqwest::multipart::Form, ClientError> {
    let part = reqwest::multipart::Part::bytes(tube).mime_str("application/json")?;
    input_form("tube", part, params)
}

fn input_form(
    name: &'static str,
    input: reqwest::multipart::Part,
    params: Option<&DesignParams>,
) -> Result<reqwest::multipart::Form, ClientError> {
    let mut form = reqwest::multipart::Form::new().part(name, input);
    if let Some(params) = params {
        let part = reqwest::multipart::Part::bytes(serde_json::to_vec(params)?)
            .mime_str("application/json")?;
        form = form.part("params", part);
    }
    Ok(form)
}

/// Client of one server with one API key.
#[derive(Clone, Debug)]
pub struct Client {
    http: reqwest::Client,
    base_url: String,
    api_key: Option<String>,
}

impl Client {
    /// `base_url` like `http://127.0.0.1:8080` (no trailing `/v1`); `api_key` is sent as a bearer token.
    pub fn new(base_url: impl Into<String>, api_key: Option<String>) -> Self {
        let base_url = base_url.into().trim_end_matches('/').to_string();
        Self {
            http: reqwest::Client::new(),
            base_url,
            api_key,
        }
    }

    pub fn base_url(&self) -> &str {
        &self.base_url
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let builder = self
            .http
            .request(method, format!("{}{}", self.base_url, path));
        match &self.api_key {
            Some(key) => builder.bearer_auth(key),
            None => builder,
        }
    }

    /// Submits a mesh; answers the queued (or, for a repeated idempotency key, the existing) job.
    pub async fn submit(
        &self,
        mesh: Vec<u8>,
        file_name: &str,
        params: Option<&DesignParams>,
        options: &SubmitOptions,
    ) -> Result<Job, ClientError> {
        self.submit_form(mesh_form(mesh, file_name, params)?, options)
            .await
    }

    /// Submits a design job for a tube (stent) described by its centreline and radii, the JSON
    /// `{"centreline_mm": [[x, y, z], ...], "radius_mm": [...]}`; the server builds the mesh.
    pub async fn submit_tube(
        &self,
        tube: Vec<u8>,
        params: Option<&DesignParams>,
        options: &SubmitOptions,
    ) -> Result<Job, ClientError> {
        self.submit_form(tube_form(tube, params)?, options).await
    }

    async fn submit_form(
        &self,
        mut form: reqwest::multipart::Form,
        options: &SubmitOptions,
    ) -> Result<Job, ClientError> {
        if let Some(url) = &options.webhook_url {
            form = form.text("webhook_url", url.clone());
        }
        let mut builder = self
            .request(reqwest::Method::POST, "/v1/jobs")
            .multipart(form);
        if let Some(key) = &options.idempotency_key {
            builder = builder.header("Idempotency-Key", key);
        }
        json_of(builder.send().await?).await
    }

    /// Analyses a mesh synchronously (`POST /v1/analyses`): the verdict and the per-vertex fields.
    pub async fn analyze(
        &self,
        mesh: Vec<u8>,
        file_name: &str,
        params: Option<&DesignParams>,
    ) -> Result<SurfaceAnalysis, ClientError> {
        let form = mesh_form(mesh, file_name, params)?;
        json_of(
            self.request(reqwest::Method::POST, "/v1/analyses")
                .multipart(form)
                .send()
                .await?,
        )
        .await
    }

    pub async fn job(&self, id: Uuid) -> Result<Job, ClientError> {
        json_of(
            self.request(reqwest::Method::GET, &format!("/v1/jobs/{id}"))
                .send()
                .await?,
        )
        .await
    }

    pub async fn list_jobs(
        &self,
        status: Option<JobStatus>,
        page_size: Option<u32>,
        page_token: Option<&str>,
    ) -> Result<JobPage, ClientError> {
        let mut query: Vec<(&str, String)> = Vec::new();
        if let Some(s) = status {
            query.push(("status", s.name().to_string()));
        }
        if let Some(n) = page_size {
            query.push(("page_size", n.to_string()));
        }
        if let Some(t) = page_token {
            query.push(("page_token", t.to_string()));
        }
        json_of(
            self.request(reqwest::Method::GET, "/v1/jobs")
                .query(&query)
                .send()
                .await?,
        )
        .await
    }

    /// The job submitted with `idempotency_key`: a page of that one job, or an empty page.
    pub async fn jobs_by_idempotency_key(&self, key: &str) -> Result<JobPage, ClientError> {
        json_of(
            self.request(reqwest::Method::GET, "/v1/jobs")
                .query(&[("idempotency_key", key)])
                .send()
                .await?,
        )
        .await
    }

    pub async fn cancel(&self, id: Uuid) -> Result<Job, ClientError> {
        json_of(
            self.request(reqwest::Method::POST, &format!("/v1/jobs/{id}/cancel"))
                .send()
                .await?,
        )
        .await
    }

    pub async fn delete(&self, id: Uuid) -> Result<(), ClientError> {
        let response = self
            .request(reqwest::Method::DELETE, &format!("/v1/jobs/{id}"))
            .send()
            .await?;
        if response.status().is_success() {
            Ok(())
        } else {
            Err(error_of(response).await)
        }
    }

    pub async fn artifact(&self, id: Uuid, name: &str) -> Result<Download, ClientError> {
        let response = self
            .request(
                reqwest::Method::GET,
                &format!("/v1/jobs/{id}/artifacts/{name}"),
            )
            .send()
            .await?;
        if !response.status().is_success() {
            return Err(error_of(response).await);
        }
        let header = |name: &str| {
            response
                .headers()
                .get(name)
                .and_then(|v| v.to_str().ok())
                .map(str::to_string)
        };
        let media_type = header("content-type").unwrap_or_default();
        let etag = header("etag");
        Ok(Download {
            bytes: response.bytes().await?,
            media_type,
            etag,
        })
    }

    /// The job's server-sent events after `last_event_id`, decoded; ends after `done`.
    pub async fn events(
        &self,
        id: Uuid,
        last_event_id: Option<u64>,
    ) -> Result<impl Stream<Item = Result<JobEvent, ClientError>> + use<>, ClientError> {
        let mut builder = self
            .request(reqwest::Method::GET, &format!("/v1/jobs/{id}/events"))
            .header("accept", "text/event-stream");
        if let Some(last) = last_event_id {
            builder = builder.header("Last-Event-ID", last.to_string());
        }
        let response = builder.send().await?;
        if !response.status().is_success() {
            return Err(error_of(response).await);
        }
        Ok(sse_events(response.bytes_stream()))
    }

    /// Follows the event stream until the job is terminal and answers the terminal job. After a
    /// `reconnect` event (the server shuts down) it waits the time the event names and resumes
    /// after the last event it received.
    pub async fn wait(&self, id: Uuid) -> Result<Job, ClientError> {
        let mut last_seq = None;
        'stream: loop {
            let mut events = std::pin::pin!(self.events(id, last_seq).await?);
            while let Some(event) = events.next().await {
                match event? {
                    JobEvent::Done(job) => return Ok(*job),
                    JobEvent::Status { seq, .. } | JobEvent::Progress { seq, .. } => {
                        last_seq = Some(seq)
                    }
                    JobEvent::Reconnect(r) => {
                        tokio::time::sleep(std::time::Duration::from_millis(r.retry_ms)).await;
                        continue 'stream;
                    }
                }
            }
            break;
        }
        // The stream ended without `done` (for example a proxy cut it): the status tells the truth.
        self.job(id).await
    }
}

async fn json_of<T: serde::de::DeserializeOwned>(
    response: reqwest::Response,
) -> Result<T, ClientError> {
    if !response.status().is_success() {
        return Err(error_of(response).await);
    }
    let bytes = response.bytes().await?;
    Ok(serde_json::from_slice(&bytes)?)
}

async fn error_of(response: reqwest::Response) -> ClientError {
    let status = response.status();
    let is_problem = response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with(PROBLEM_MEDIA_TYPE));
    let body = match response.bytes().await {
        Ok(b) => b,
        Err(e) => return ClientError::Http(e),
    };
    if is_problem && let Ok(problem) = serde_json::from_slice::<Problem>(&body) {
        return ClientError::Problem(Box::new(problem));
    }
    ClientError::Unexpected {
        status: status.as_u16(),
        body: String::from_utf8_lossy(&body).into_owned(),
    }
}

/// One raw server-sent event.
#[derive(Default)]
struct RawEvent {
    id: Option<String>,
    event: Option<String>,
    data: String,
}

fn decode_event(raw: RawEvent) -> Result<Option<JobEvent>, ClientError> {
    let seq = raw
        .id
        .as_deref()
        .and_then(|s| s.parse::<u64>().ok())
        .unwrap_or(0);
    Ok(match raw.event.as_deref() {
        Some("status") => Some(JobEvent::Status {
            seq,
            data: serde_json::from_str::<StatusEvent>(&raw.data)?,
        }),
        Some("progress") => Some(JobEvent::Progress {
            seq,
            data: serde_json::from_str::<Progress>(&raw.data)?,
        }),
        Some("done") => Some(JobEvent::Done(Box::new(serde_json::from_str::<Job>(
            &raw.data,
        )?))),
        Some("reconnect") => Some(JobEvent::Reconnect(serde_json::from_str::<ReconnectEvent>(
            &raw.data,
        )?)),
        _ => None,
    })
}

/// Decodes a text/event-stream byte stream (the WHATWG event-stream format) into job events.
fn sse_events(
    bytes: impl Stream<Item = reqwest::Result<Bytes>> + Unpin,
) -> impl Stream<Item = Result<JobEvent, ClientError>> {
    futures::stream::unfold(
        (bytes, Vec::<u8>::new(), RawEvent::default(), false),
        |(mut bytes, mut buffer, mut current, finished)| async move {
            if finished {
                return None;
            }
            loop {
                if let Some(pos) = buffer.iter().position(|&b| b == b'\n') {
                    let line: Vec<u8> = buffer.drain(..=pos).collect();
                    let line = String::from_utf8_lossy(&line);
                    let line = line.trim_end_matches(['\n', '\r']);
                    if line.is_empty() {
                        let raw = std::mem::take(&mut current);
                        if raw.event.is_none() && raw.data.is_empty() {
                            continue;
                        }
                        match decode_event(raw) {
                            Ok(Some(event)) => {
                                let done =
                                    matches!(event, JobEvent::Done(_) | JobEvent::Reconnect(_));
                                return Some((Ok(event), (bytes, buffer, current, done)));
                            }
                            Ok(None) => continue,
                            Err(e) => return Some((Err(e), (bytes, buffer, current, true))),
                        }
                    }
                    if line.starts_with(':') {
                        continue;
                    }
                    let (field, value) = match line.split_once(':') {
                        Some((f, v)) => (f, v.strip_prefix(' ').unwrap_or(v)),
                        None => (line, ""),
                    };
                    match field {
                        "id" => current.id = Some(value.to_string()),
                        "event" => current.event = Some(value.to_string()),
                        "data" => {
                            if !current.data.is_empty() {
                                current.data.push('\n');
                            }
                            current.data.push_str(value);
                        }
                        _ => {}
                    }
                    continue;
                }
                match bytes.next().await {
                    Some(Ok(chunk)) => buffer.extend_from_slice(&chunk),
                    Some(Err(e)) => {
                        return Some((Err(ClientError::Http(e)), (bytes, buffer, current, true)));
                    }
                    None => return None,
                }
            }
        },
    )
}
