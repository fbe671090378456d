//! Process configuration (flags and environment) and the `serve`, `worker`, `migrate` and `keys`
//! commands.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use tokio::sync::watch;

use server::db::Db;
use server::http::{AppState, Limits};
use server::hub::Hub;
use server::storage::Storage;
use server::store;
use server::webhook_url::WebhookPolicy;
use server::worker::{WorkerConfig, WorkerContext};

/// Where state lives: database and object storage.
#[derive(Args, Clone, Debug)]
pub struct StoreArgs {
    /// Directory of the embedded SQLite file and the local artifacts.
    #[arg(long, env = "AUXETIC_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// Database URL; `postgres://...` switches to PostgreSQL (default: SQLite in the data dir).
    #[arg(long, env = "AUXETIC_DATABASE_URL")]
    pub database_url: Option<String>,
    /// Object storage; `s3://bucket/prefix` switches to S3 (endpoint and credentials from the
    /// AWS_* environment variables) (default: the data dir).
    #[arg(long, env = "AUXETIC_ARTIFACTS_URL")]
    pub artifacts_url: Option<String>,
    /// Largest input mesh, in faces.
    #[arg(long, env = "AUXETIC_FACES_MAX", default_value_t = 500_000)]
    pub faces_max: usize,
}

/// Settings of the HTTP API.
#[derive(Args, Clone, Debug)]
pub struct ApiArgs {
    /// Address to listen on.
    #[arg(long, env = "AUXETIC_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Largest request body in bytes.
    #[arg(long, env = "AUXETIC_BODY_BYTES_MAX", default_value_t = 64 * 1024 * 1024)]
    pub body_bytes_max: usize,
    /// Largest mesh part in bytes.
    #[arg(long, env = "AUXETIC_MESH_BYTES_MAX", default_value_t = 48 * 1024 * 1024)]
    pub mesh_bytes_max: usize,
    /// Largest `triangles_target` accepted (the OpenAPI document states it as the maximum).
    #[arg(long, env = "AUXETIC_TRIANGLES_MAX", default_value_t = server::http::TRIANGLES_MAX_DEFAULT)]
    pub triangles_max: u64,
    /// Queued plus running jobs per tenant.
    #[arg(long, env = "AUXETIC_TENANT_ACTIVE_JOBS_MAX", default_value_t = 20)]
    pub tenant_active_jobs_max: i64,
    /// How often event streams re-read the database without a wake-up.
    #[arg(long, env = "AUXETIC_SSE_POLL_MS", default_value_t = 1000)]
    pub sse_poll_ms: u64,
    /// Seconds the API keeps answering after a shutdown signal, with `/readyz` at 503, even with
    /// no job to wait for: the time a load balancer needs to see `/readyz` fail and stop sending
    /// requests here. The listener closes when this window and the workers' grace have both
    /// ended.
    #[arg(long, env = "AUXETIC_SHUTDOWN_DRAIN_S", default_value_t = 5.0)]
    pub shutdown_drain_s: f64,
    /// TEST ONLY: every submission's input check waits this long first, so tests can hang up or
    /// kill the process mid-check. Never set in production.
    #[arg(
        long,
        env = "AUXETIC_TEST_CHECK_DELAY_MS",
        default_value_t = 0,
        hide = true
    )]
    pub test_check_delay_ms: u64,
}

/// Where webhooks may be delivered.
#[derive(Args, Clone, Copy, Debug)]
pub struct WebhookArgs {
    /// Let webhook URLs point at loopback, private, link-local and other non-public addresses,
    /// for self-hosted set-ups whose receivers share the machine or its network. Off by
    /// default: a tenant could otherwise make the service call its neighbours.
    #[arg(long, env = "AUXETIC_WEBHOOK_ALLOW_PRIVATE_NETWORKS")]
    pub webhook_allow_private_networks: bool,
}

impl WebhookArgs {
    pub fn policy(&self) -> WebhookPolicy {
        WebhookPolicy {
            allow_private_networks: self.webhook_allow_private_networks,
        }
    }
}

/// Where the process's Prometheus metrics are served.
#[derive(Args, Clone, Debug)]
pub struct MetricsArgs {
    /// Address of a separate listener for `GET /metrics` (Prometheus text format), for the
    /// operators' network: it counts every tenant together, so it is never on the API's
    /// listener. Unset: no metrics are kept.
    #[arg(long, env = "AUXETIC_METRICS_ADDR")]
    pub metrics_addr: Option<String>,
}

impl MetricsArgs {
    /// Starts the metrics listener when an address is set.
    async fn spawn(
        &self,
        db: &Db,
        shutdown: &watch::Receiver<bool>,
    ) -> anyhow::Result<Option<tokio::task::JoinHandle<()>>> {
        match self.metrics_addr.as_deref().filter(|a| !a.is_empty()) {
            Some(addr) => Ok(Some(
                server::metrics::spawn_listener(addr, db.clone(), shutdown.clone()).await?,
            )),
            None => Ok(None),
        }
    }
}

/// Settings of the workers (and of what runs beside them in every `serve` and `worker`
/// process: webhook delivery and metrics).
#[derive(Args, Clone, Debug)]
pub struct WorkerArgs {
    /// Jobs run at once by this process.
    #[arg(long, env = "AUXETIC_WORKERS", default_value_t = 1)]
    pub workers: usize,
    /// Lease of a running attempt; renewed every third of it.
    #[arg(long, env = "AUXETIC_LEASE_MS", default_value_t = 30_000)]
    pub lease_ms: i64,
    /// Idle poll interval.
    #[arg(long, env = "AUXETIC_POLL_MS", default_value_t = 1000)]
    pub poll_ms: u64,
    /// First retry delay after a transient failure; doubles per attempt.
    #[arg(long, env = "AUXETIC_RETRY_BASE_MS", default_value_t = 5000)]
    pub retry_base_ms: i64,
    /// Attempts per job before it fails.
    #[arg(long, env = "AUXETIC_ATTEMPTS_MAX", default_value_t = 3)]
    pub attempts_max: i64,
    /// Seconds running jobs may continue after a shutdown signal before they are released.
    #[arg(long, env = "AUXETIC_SHUTDOWN_GRACE_S", default_value_t = 30.0)]
    pub shutdown_grace_s: f64,
    /// Shortest interval between two progress events of one job.
    #[arg(long, env = "AUXETIC_PROGRESS_INTERVAL_MS", default_value_t = 250)]
    pub progress_interval_ms: u64,
    /// How often a running job's cancellation flag is read: a cancel request stops the solver
    /// within about this long.
    #[arg(long, env = "AUXETIC_CANCEL_POLL_MS", default_value_t = 250)]
    pub cancel_poll_ms: u64,
    /// Webhook outbox poll interval.
    #[arg(long, env = "AUXETIC_WEBHOOK_POLL_MS", default_value_t = 1000)]
    pub webhook_poll_ms: u64,
    #[command(flatten)]
    pub webhooks: WebhookArgs,
    #[command(flatten)]
    pub metrics: MetricsArgs,
    /// TEST ONLY: slows every job down (every stage, the wait before the pipeline included, lasts
    /// at least this long after its first progress event) so tests can cancel, stop or kill a job
    /// in a given stage. Never set in production.
    /// An empty value (`AUXETIC_TEST_STAGE_DELAY_MS=`) is the same as unset.
    #[arg(
        long,
        env = "AUXETIC_TEST_STAGE_DELAY_MS",
        default_value_t = 0,
        value_parser = millis_or_zero_when_empty,
        hide = true
    )]
    pub test_stage_delay_ms: u64,
}

/// Milliseconds, with an empty value meaning none: shells and compose files often set a
/// variable to nothing to switch it off.
fn millis_or_zero_when_empty(value: &str) -> Result<u64, String> {
    let value = value.trim();
    if value.is_empty() {
        return Ok(0);
    }
    value
        .parse()
        .map_err(|e| format!("expected milliseconds as a whole number, got {value:?}: {e}"))
}

/// Opens the database (migrating it) and the object store.
pub async fn open_stores(args: &StoreArgs) -> anyhow::Result<(Db, Storage)> {
    std::fs::create_dir_all(&args.data_dir)
        .with_context(|| format!("cannot create the data dir {}", args.data_dir.display()))?;
    let url = match &args.database_url {
        Some(url) => url.clone(),
        None => format!(
            "sqlite://{}?mode=rwc",
            args.data_dir.join("auxetic.db").display()
        ),
    };
    let db = Db::connect(&url).await?;
    db.migrate().await?;
    let storage = Storage::open(args.artifacts_url.as_deref(), &args.data_dir)?;
    Ok((db, storage))
}

/// On first start with an empty database: creates the `default` tenant and prints its key once
/// (stderr, clearly marked; also `<data-dir>/initial-api-key` with mode 0600 for local storage).
pub async fn bootstrap_tenant(db: &Db, storage: &Storage, data_dir: &Path) -> anyhow::Result<()> {
    if store::tenant_count(db).await? > 0 {
        return Ok(());
    }
    let key = store::create_api_key(db, "default").await?;
    eprintln!("================================================================");
    eprintln!("auxetic: created tenant `default`. Its API key (shown once):");
    eprintln!("AUXETIC_API_KEY={key}");
    if storage.is_local {
        let path = data_dir.join("initial-api-key");
        write_private(&path, &key)?;
        eprintln!("(also written to {})", path.display());
    }
    eprintln!("================================================================");
    Ok(())
}

fn write_private(path: &Path, text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    #[cfg(unix)]
    use std::os::unix::fs::OpenOptionsExt;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    options.mode(0o600);
    let mut file = options
        .open(path)
        .with_context(|| format!("cannot write {}", path.display()))?;
    writeln!(file, "{text}")?;
    Ok(())
}

fn worker_context(
    db: &Db,
    storage: &Storage,
    hub: &Hub,
    args: &WorkerArgs,
    faces_max: usize,
) -> WorkerContext {
    let host = std::env::var("HOSTNAME").unwrap_or_else(|_| "host".into());
    WorkerContext {
        db: db.clone(),
        storage: storage.clone(),
        hub: hub.clone(),
        config: WorkerConfig {
            concurrency: args.workers,
            lease_ms: args.lease_ms.max(100),
            poll_ms: args.poll_ms.max(10),
            retry_base_ms: args.retry_base_ms.max(0),
            shutdown_grace: Duration::from_secs_f64(args.shutdown_grace_s.max(0.0)),
            progress_interval_ms: args.progress_interval_ms,
            cancel_poll_ms: args.cancel_poll_ms.max(10),
            faces_max,
            test_stage_delay_ms: args.test_stage_delay_ms,
        },
        process_id: format!(
            "{host}-{}-{}",
            std::process::id(),
            &uuid::Uuid::now_v7().simple().to_string()[24..]
        ),
    }
}

/// A watch that becomes true on SIGINT or SIGTERM.
fn shutdown_signal() -> watch::Receiver<bool> {
    let (tx, rx) = watch::channel(false);
    tokio::spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        let term = async {
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(_) => std::future::pending::<()>().await,
            }
        };
        #[cfg(not(unix))]
        let term = std::future::pending::<()>();
        tokio::select! {
            _ = ctrl_c => {}
            _ = term => {}
        }
        tracing::info!("shutdown signal received: no new work is taken");
        let _ = tx.send(true);
        // Keep the sender alive so receivers never see a closed channel.
        std::future::pending::<()>().await;
    });
    rx
}

/// `auxetic serve`: the API and, unless `workers` is 0, in-process workers.
pub async fn serve(
    store_args: StoreArgs,
    api_args: ApiArgs,
    worker_args: WorkerArgs,
) -> anyhow::Result<()> {
    let (db, storage) = open_stores(&store_args).await?;
    bootstrap_tenant(&db, &storage, &store_args.data_dir).await?;
    let hub = Hub::new();
    hub.spawn_listener(&db);
    let shutdown = shutdown_signal();
    let metrics = worker_args.metrics.spawn(&db, &shutdown).await?;
    let listener = tokio::net::TcpListener::bind(&api_args.listen)
        .await
        .with_context(|| format!("cannot listen on {}", api_args.listen))?;
    let local = listener.local_addr()?;
    tracing::info!(address = %local, "listening");
    // A machine-readable line for scripts and tests that ask for port 0.
    eprintln!("auxetic: listening on http://{local}");
    let state = AppState {
        db: db.clone(),
        storage: storage.clone(),
        hub: hub.clone(),
        limits: Limits {
            body_bytes_max: api_args.body_bytes_max,
            mesh_bytes_max: api_args.mesh_bytes_max,
            faces_max: store_args.faces_max,
            // Beyond the solver's own range the limit would be a promise no job could keep.
            triangles_max: api_args
                .triangles_max
                .min(solver::params::TRIANGLES_TARGET_MAX as u64),
            tenant_active_jobs_max: api_args.tenant_active_jobs_max,
            attempts_max: worker_args.attempts_max.max(1),
            sse_poll_ms: api_args.sse_poll_ms.max(10),
        },
        webhook_policy: worker_args.webhooks.policy(),
        shutdown: shutdown.clone(),
        test_check_delay_ms: api_args.test_check_delay_ms,
    };
    let webhooks = tokio::spawn(server::webhooks::run_delivery_loop(
        db.clone(),
        Duration::from_millis(worker_args.webhook_poll_ms),
        worker_args.webhooks.policy(),
        shutdown.clone(),
    ));
    let workers = (worker_args.workers > 0).then(|| {
        tokio::spawn(server::worker::run_workers(
            worker_context(&db, &storage, &hub, &worker_args, store_args.faces_max),
            shutdown.clone(),
        ))
    });
    // The listener stays open for the drain window and until this process's workers have
    // finished or handed back their jobs, whichever ends later: meanwhile the API answers,
    // `/readyz` says 503 so a load balancer drains the process, and event streams end with a
    // `reconnect` event (http/health.rs, http/events.rs). Without the window an idle or API-only
    // process would refuse connections before the load balancer had noticed.
    let drain = Duration::from_secs_f64(api_args.shutdown_drain_s.max(0.0));
    let mut http_shutdown = shutdown.clone();
    axum::serve(listener, server::http::router(state))
        .with_graceful_shutdown(async move {
            let _ = http_shutdown.wait_for(|v| *v).await;
            let workers_stopped = async {
                if let Some(w) = workers {
                    let _ = w.await;
                }
            };
            tokio::join!(tokio::time::sleep(drain), workers_stopped);
            tracing::info!("drain window over and workers stopped; closing the listener");
        })
        .await?;
    let _ = webhooks.await;
    if let Some(m) = metrics {
        let _ = m.await;
    }
    tracing::info!("stopped");
    Ok(())
}

/// `auxetic worker`: workers (and webhook delivery) without the API.
pub async fn work(store_args: StoreArgs, worker_args: WorkerArgs) -> anyhow::Result<()> {
    let (db, storage) = open_stores(&store_args).await?;
    let hub = Hub::new();
    hub.spawn_listener(&db);
    let shutdown = shutdown_signal();
    let metrics = worker_args.metrics.spawn(&db, &shutdown).await?;
    let webhooks = tokio::spawn(server::webhooks::run_delivery_loop(
        db.clone(),
        Duration::from_millis(worker_args.webhook_poll_ms),
        worker_args.webhooks.policy(),
        shutdown.clone(),
    ));
    tracing::info!(workers = worker_args.workers, "worker started");
    server::worker::run_workers(
        worker_context(&db, &storage, &hub, &worker_args, store_args.faces_max),
        shutdown,
    )
    .await;
    let _ = webhooks.await;
    if let Some(m) = metrics {
        let _ = m.await;
    }
    tracing::info!("stopped");
    Ok(())
}

/// `auxetic migrate`.
pub async fn migrate(store_args: StoreArgs) -> anyhow::Result<()> {
    open_stores(&store_args).await?;
    eprintln!("auxetic: migrations applied");
    Ok(())
}

/// `auxetic keys create --tenant NAME`: prints the new key alone on stdout.
pub async fn create_key(store_args: StoreArgs, tenant: &str) -> anyhow::Result<()> {
    let (db, _) = open_stores(&store_args).await?;
    let key = store::create_api_key(&db, tenant).await?;
    println!("{key}");
    Ok(())
}

/// `auxetic tenants webhook --tenant NAME [--url URL]`: prints the tenant's signing secret. The
/// URL is held to the same policy as a job's.
pub async fn set_webhook(
    store_args: StoreArgs,
    tenant: &str,
    url: Option<&str>,
    policy: WebhookPolicy,
) -> anyhow::Result<()> {
    if let Some(url) = url {
        server::webhook_url::resolved_checked_url(url, policy).await?;
    }
    let (db, _) = open_stores(&store_args).await?;
    let t = store::ensure_tenant(&db, tenant).await?;
    store::set_tenant_webhook(&db, &t.id, url).await?;
    println!("{}", t.webhook_secret);
    Ok(())
}
