//! The event stream of a job (`GET /v1/jobs/{id}/events`): server-sent events read from the
//! job's event log after the client's last id, woken by the hub.

use std::convert::Infallible;
use std::time::Duration;

use axum::Router;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use futures::Stream;

use super::jobs::load_job;
use super::responses::{BadRequest, NotFound, Unauthorized};
use super::{AppState, Auth};
use crate::error::ApiError;
use crate::hub::Wake;
use crate::store::{self, Tenant};
use crate::views::job_view;

/// The event endpoint.
pub fn router() -> Router<AppState> {
    Router::new().route("/v1/jobs/{id}/events", get(job_events))
}

/// The OpenAPI paths of this module.
#[derive(utoipa::OpenApi)]
#[openapi(
    paths(job_events),
    components(schemas(JobStreamEventData)),
    modifiers(&DataIsJsonText)
)]
pub struct Doc;

/// One server-sent event of a job's stream, by its fields. On the wire it is the lines
/// `id: 17`, `event: progress` and `data: {...}` followed by an empty line; comment lines
/// (`: keep-alive`) come every 15 s. Every field of an event is text on the wire, so the schema
/// gives `id` and `data` as strings (schemathesis validates each event against it), and the
/// JSON inside `data` by its `contentSchema`.
#[derive(utoipa::ToSchema)]
#[allow(dead_code)]
pub struct JobStreamEvent {
    /// The job's event sequence number (decimal digits), on `status` and `progress`: send it
    /// back as `Last-Event-ID` to resume after it.
    #[schema(value_type = Option<String>, pattern = "^[0-9]+$")]
    id: Option<u64>,
    event: JobStreamEventKind,
    /// The JSON text of the `data:` line (its `contentSchema` is `JobStreamEventData`): a
    /// `StatusEvent` for `status`, a `Progress` for `progress`, the terminal `Job` for `done`, a
    /// `ReconnectEvent` for `reconnect`.
    #[schema(value_type = String, content_media_type = "application/json")]
    data: JobStreamEventData,
    /// On `reconnect` only: milliseconds to wait before reconnecting.
    retry: Option<u64>,
}

/// Gives the `data` of `JobStreamEvent` its `contentSchema`, which the derive cannot write: the
/// JSON text of the line is a `JobStreamEventData`.
struct DataIsJsonText;

impl utoipa::Modify for DataIsJsonText {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::{Ref, RefOr, Schema};
        let event = openapi
            .components
            .as_mut()
            .and_then(|c| c.schemas.get_mut("JobStreamEvent"));
        if let Some(RefOr::T(Schema::Object(event))) = event
            && let Some(RefOr::T(Schema::Object(data))) = event.properties.get_mut("data")
        {
            data.content_schema =
                Some(Box::new(Ref::from_schema_name("JobStreamEventData").into()));
        }
    }
}

/// The `event:` field of a job's server-sent event.
#[derive(utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
#[allow(dead_code)]
pub enum JobStreamEventKind {
    /// The job's status changed (queued, running, a terminal state), with its attempt.
    Status,
    /// A stage's progress: stage, fraction, iteration and residual.
    Progress,
    /// The job is terminal; the stream ends after this event.
    Done,
    /// The server shuts down; the stream ends after this event: reconnect with `Last-Event-ID`.
    Reconnect,
}

/// The `data:` of a job's server-sent event, by its `event:`.
#[derive(utoipa::ToSchema)]
#[serde(untagged)]
#[allow(dead_code)]
pub enum JobStreamEventData {
    Status(api::StatusEvent),
    Progress(api::Progress),
    Done(Box<api::Job>),
    Reconnect(api::ReconnectEvent),
}

/// Server-sent events of a job: `status`, `progress` and a final `done` or `reconnect`.
///
/// Every `status` and `progress` event carries the job's sequence number as `id:`; reconnect
/// with `Last-Event-ID` to resume without loss or duplicates. `done` carries the terminal job
/// and closes the stream. `reconnect` (data: `ReconnectEvent`, no `id:`) closes the stream when
/// the server shuts down before the job is done: wait `retry_ms`, then reconnect (through the
/// load balancer, which no longer routes here) with `Last-Event-ID`.
#[utoipa::path(
    get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(
        ("id" = String, Path, description = "Job id"),
        ("Last-Event-ID" = Option<String>, Header, description = "Resume after this sequence number"),
    ),
    responses(
        (status = 200, description = "A text/event-stream of status, progress and done events, or reconnect when the server shuts down: each event is `id:` (its sequence number, on status and progress), `event:` and one `data:` line of JSON, described by `JobStreamEvent`", content_type = "text/event-stream", body = JobStreamEvent),
        (status = 400, response = BadRequest),
        (status = 401, response = Unauthorized),
        (status = 404, response = NotFound),
    )
)]
async fn job_events(
    State(state): State<AppState>,
    Auth(tenant): Auth,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let row = load_job(&state, &tenant, &id).await?;
    let last_seq = last_event_id_of(&headers)?;
    let stream = event_stream(state, tenant, row.id.to_string(), last_seq);
    Ok(Sse::new(stream)
        .keep_alive(
            KeepAlive::new()
                .interval(Duration::from_secs(15))
                .text("keep-alive"),
        )
        .into_response())
}

/// The sequence number of `Last-Event-ID`, 0 when absent.
fn last_event_id_of(headers: &HeaderMap) -> Result<i64, ApiError> {
    match headers.get("last-event-id") {
        None => Ok(0),
        Some(v) => v
            .to_str()
            .ok()
            .and_then(|s| s.trim().parse::<i64>().ok())
            .filter(|n| *n >= 0)
            .ok_or_else(|| {
                ApiError::field(
                    StatusCode::BAD_REQUEST,
                    "invalid_last_event_id",
                    "Last-Event-ID",
                    "Last-Event-ID must be a sequence number this stream sent",
                )
            }),
    }
}

/// How long a client should wait before it reconnects after a `reconnect` event: long enough
/// for a load balancer to have seen this process's `/readyz` fail.
const RECONNECT_RETRY_MS: u64 = 1000;

/// The `reconnect` event that ends a stream when the process shuts down. It carries no `id:`,
/// so the client's `Last-Event-ID` stays the last job event it received.
fn reconnect_event() -> Event {
    let data = serde_json::to_string(&api::ReconnectEvent {
        reason: "shutting_down".into(),
        retry_ms: RECONNECT_RETRY_MS,
    })
    .unwrap_or_default();
    Event::default()
        .event("reconnect")
        .retry(Duration::from_millis(RECONNECT_RETRY_MS))
        .data(data)
}

fn event_stream(
    state: AppState,
    tenant: Tenant,
    job_id: String,
    mut last_seq: i64,
) -> impl Stream<Item = Result<Event, Infallible>> {
    async_stream::stream! {
        let mut wakes = state.hub.subscribe();
        let mut shutdown = state.shutdown.clone();
        loop {
            if *shutdown.borrow() {
                yield Ok(reconnect_event());
                break;
            }
            // Read the job before its events: if it was terminal then, every event is already in the table.
            let job = match store::job_by_id(&state.db, &tenant.id, &job_id).await {
                Ok(Some(job)) => job,
                Ok(None) => break,
                Err(e) => { tracing::warn!(error = format!("{e:#}"), "event stream read failed"); break; }
            };
            let events = match store::events_after(&state.db, &job_id, last_seq, 500).await {
                Ok(events) => events,
                Err(e) => { tracing::warn!(error = format!("{e:#}"), "event stream read failed"); break; }
            };
            let got_events = !events.is_empty();
            for e in events {
                last_seq = e.seq;
                yield Ok(Event::default().id(e.seq.to_string()).event(e.kind).data(e.data));
            }
            if got_events {
                continue;
            }
            if job.status.is_terminal() {
                let artifacts = store::artifacts_of(&state.db, &job_id).await.unwrap_or_default();
                let body = serde_json::to_string(&job_view(&job, &artifacts)).unwrap_or_default();
                yield Ok(Event::default().event("done").data(body));
                break;
            }
            let timeout = tokio::time::sleep(Duration::from_millis(state.limits.sse_poll_ms));
            tokio::pin!(timeout);
            loop {
                tokio::select! {
                    _ = &mut timeout => break,
                    _ = shutdown.changed() => break,
                    wake = wakes.recv() => match wake {
                        Ok(Wake::Job(id)) if id == job_id => break,
                        Ok(_) => continue,
                        // Lagged: something was missed, so re-read.
                        Err(_) => break,
                    },
                }
            }
        }
    }
}
