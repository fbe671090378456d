//! Webhooks on terminal job states: an outbox row written in the job's terminal transaction,
//! delivered by a background loop with retries, signed per the Standard Webhooks specification.
//!
//! Delivery is at least once (two processes may race on one row, or a receiver may time out after
//! accepting); receivers deduplicate by the `webhook-id` header, as the specification intends.

use std::time::Duration;

use base64::Engine;
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use sqlx::{Any, Row, Transaction};

use crate::db::{Db, now_ms};
use crate::error::with_sources;
use crate::store::{self, StoreError};
use crate::webhook_url::{PublicOnlyResolver, WebhookPolicy, WebhookUrlError, checked_url};

/// Deliveries are attempted this many times before the row is left as undeliverable.
pub const DELIVERY_ATTEMPTS_MAX: i64 = 12;

/// Why one delivery did not reach its receiver.
#[derive(Debug, thiserror::Error)]
pub enum DeliveryError {
    #[error("the tenant's webhook secret is not a base64 `whsec_` secret")]
    Secret,
    #[error("cannot reach the receiver: {0}")]
    Request(#[from] reqwest::Error),
    #[error("the receiver answered {0}")]
    Status(reqwest::StatusCode),
    #[error(transparent)]
    Refused(#[from] WebhookUrlError),
}

/// Writes the outbox row for a job that just reached a terminal state, when the job or its
/// tenant names a webhook URL. Runs inside the terminal transaction so the notification exists
/// exactly when the state change does.
pub async fn enqueue_in(
    tx: &mut Transaction<'static, Any>,
    tenant_id: &str,
    job_id: &str,
) -> Result<(), StoreError> {
    let Some(job) = store::job_in(&mut **tx, tenant_id, job_id).await? else {
        return Ok(());
    };
    let tenant_url: Option<String> = sqlx::query("SELECT webhook_url FROM tenants WHERE id = $1")
        .bind(tenant_id)
        .fetch_one(&mut **tx)
        .await?
        .try_get("webhook_url")?;
    let Some(url) = job.webhook_url.clone().or(tenant_url) else {
        return Ok(());
    };
    let artifacts = store::artifacts_in(&mut **tx, job_id).await?;
    let view = crate::views::job_view(&job, &artifacts);
    let now = now_ms();
    let body = serde_json::json!({
        "type": format!("job.{}", view.status.name()),
        "timestamp": crate::db::rfc3339(now),
        "data": view,
    });
    sqlx::query("INSERT INTO webhook_outbox (id, tenant_id, job_id, url, body, attempts, next_attempt_at, created_at) VALUES ($1, $2, $3, $4, $5, 0, $6, $6)")
        .bind(format!("msg_{}", uuid::Uuid::now_v7().simple()))
        .bind(tenant_id)
        .bind(job_id)
        .bind(url)
        .bind(body.to_string())
        .bind(now)
        .execute(&mut **tx)
        .await?;
    Ok(())
}

/// The `webhook-signature` value for a message: `v1,` and the base64 HMAC-SHA256 of
/// `id.timestamp.body` keyed by the base64-decoded part of the `whsec_` secret.
pub fn signature(
    secret: &str,
    id: &str,
    timestamp_s: i64,
    body: &str,
) -> Result<String, DeliveryError> {
    let key = base64::engine::general_purpose::STANDARD
        .decode(secret.strip_prefix("whsec_").unwrap_or(secret))
        .map_err(|_| DeliveryError::Secret)?;
    let mut mac =
        <Hmac<Sha256> as KeyInit>::new_from_slice(&key).map_err(|_| DeliveryError::Secret)?;
    mac.update(format!("{id}.{timestamp_s}.{body}").as_bytes());
    Ok(format!(
        "v1,{}",
        base64::engine::general_purpose::STANDARD.encode(mac.finalize().into_bytes())
    ))
}

/// The client deliveries are made with: no redirects (a receiver could redirect to an address
/// the policy refuses) and no proxy (the resolver must see the names it connects to); unless
/// private networks are allowed, host names resolve through `PublicOnlyResolver`.
pub fn delivery_client(policy: WebhookPolicy) -> reqwest::Client {
    let mut builder = reqwest::Client::builder()
        .timeout(Duration::from_secs(10))
        .redirect(reqwest::redirect::Policy::none())
        .no_proxy();
    if !policy.allow_private_networks {
        builder = builder.dns_resolver(std::sync::Arc::new(PublicOnlyResolver));
    }
    builder.build().unwrap_or_default()
}

/// Delivers due outbox rows until `shutdown` fires; never blocks a worker (it is its own task).
pub async fn run_delivery_loop(
    db: Db,
    poll: Duration,
    policy: WebhookPolicy,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
) {
    let http = delivery_client(policy);
    loop {
        if let Err(e) = deliver_due(&db, &http, policy).await {
            tracing::warn!(error = format!("{e:#}"), "webhook delivery pass failed");
        }
        tokio::select! {
            _ = tokio::time::sleep(poll) => {}
            _ = shutdown.changed() => return,
        }
    }
}

/// One pass over the due outbox rows; answers how many were delivered. A URL the policy refuses
/// (a literal address; names are refused by the client's resolver) is not called.
pub async fn deliver_due(
    db: &Db,
    http: &reqwest::Client,
    policy: WebhookPolicy,
) -> Result<usize, StoreError> {
    let now = now_ms();
    let rows = sqlx::query(
        "SELECT o.id, o.url, o.body, o.attempts, o.next_attempt_at, t.webhook_secret FROM webhook_outbox o JOIN tenants t ON t.id = o.tenant_id \
         WHERE o.delivered_at IS NULL AND o.next_attempt_at <= $1 AND o.attempts < $2 ORDER BY o.next_attempt_at LIMIT 20",
    )
    .bind(now)
    .bind(DELIVERY_ATTEMPTS_MAX)
    .fetch_all(&db.pool)
    .await?;
    let mut delivered = 0;
    for row in rows {
        let id: String = row.try_get("id")?;
        let url: String = row.try_get("url")?;
        let body: String = row.try_get("body")?;
        let attempts: i64 = row.try_get("attempts")?;
        let due: i64 = row.try_get("next_attempt_at")?;
        let secret: String = row.try_get("webhook_secret")?;
        // Take the row for a minute so other processes skip it while this one delivers.
        let taken = sqlx::query("UPDATE webhook_outbox SET next_attempt_at = $1 WHERE id = $2 AND next_attempt_at = $3 AND delivered_at IS NULL")
            .bind(now + 60_000)
            .bind(&id)
            .bind(due)
            .execute(&db.pool)
            .await?
            .rows_affected();
        if taken != 1 {
            continue;
        }
        let timestamp_s = now / 1000;
        let result: Result<(), DeliveryError> = async {
            checked_url(&url, policy)?;
            let response = http
                .post(&url)
                .header("content-type", "application/json")
                .header("webhook-id", &id)
                .header("webhook-timestamp", timestamp_s.to_string())
                .header(
                    "webhook-signature",
                    signature(&secret, &id, timestamp_s, &body)?,
                )
                .body(body.clone())
                .send()
                .await?;
            if !response.status().is_success() {
                return Err(DeliveryError::Status(response.status()));
            }
            Ok(())
        }
        .await;
        match result {
            Ok(()) => {
                sqlx::query("UPDATE webhook_outbox SET delivered_at = $1, attempts = attempts + 1, last_error = NULL WHERE id = $2")
                    .bind(now_ms())
                    .bind(&id)
                    .execute(&db.pool)
                    .await?;
                delivered += 1;
            }
            Err(e) => {
                let delay = crate::retry::backoff_ms(attempts + 1, 5_000);
                let error = with_sources(&e);
                tracing::info!(webhook_id = %id, error = %error, retry_in_ms = delay, "webhook delivery failed");
                sqlx::query("UPDATE webhook_outbox SET attempts = attempts + 1, next_attempt_at = $1, last_error = $2 WHERE id = $3")
                    .bind(now_ms() + delay)
                    .bind(error)
                    .bind(&id)
                    .execute(&db.pool)
                    .await?;
            }
        }
    }
    Ok(delivered)
}
