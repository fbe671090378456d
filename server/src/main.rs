//! The `auxetic` binary: the design service (`serve`, `worker`, `migrate`, `keys`, `tenants`) and
//! the local pipeline (`analyze`, `design`, `example`).

use std::io::IsTerminal;
use std::path::PathBuf;

mod app;
mod local;

use app::{ApiArgs, StoreArgs, WebhookArgs, WorkerArgs};
use clap::{Parser, Subcommand};
use local::ParamFlags;

#[derive(Parser)]
#[command(
    name = "auxetic",
    version,
    about = "Design programmable auxetic surfaces"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the HTTP API with in-process workers (`--workers 0` for API only).
    Serve {
        #[command(flatten)]
        store: StoreArgs,
        #[command(flatten)]
        api: ApiArgs,
        #[command(flatten)]
        worker: WorkerArgs,
    },
    /// Run workers only.
    Worker {
        #[command(flatten)]
        store: StoreArgs,
        #[command(flatten)]
        worker: WorkerArgs,
    },
    /// Apply database migrations and exit.
    Migrate {
        #[command(flatten)]
        store: StoreArgs,
    },
    /// API keys.
    Keys {
        #[command(subcommand)]
        command: KeysCommand,
    },
    /// Tenant settings.
    Tenants {
        #[command(subcommand)]
        command: TenantsCommand,
    },
    /// Check feasibility: validation, repair, scale ratio, verdict (exit 0 feasible, 1 infeasible, 2 bad input).
    Analyze {
        input: PathBuf,
        #[arg(long)]
        out: Option<PathBuf>,
        #[command(flatten)]
        params: ParamFlags,
        #[arg(long, env = "AUXETIC_FACES_MAX", default_value_t = 2_000_000)]
        faces_max: usize,
    },
    /// Write a surface of the built-in corpus as OBJ (mm), or list them with --list.
    Example {
        /// The surface's name (see --list).
        #[arg(required_unless_present = "list")]
        name: Option<String>,
        /// Name every corpus surface with a one-line description.
        #[arg(long)]
        list: bool,
        /// clean (uniform triangles) or cad (graded density, slivers and fans, as CAD tools export).
        #[arg(long, default_value = "clean", value_parser = ["clean", "cad"])]
        triangulation: String,
        /// Write to this file instead of stdout.
        #[arg(short, long)]
        out: Option<PathBuf>,
    },
    /// Run the whole pipeline locally and write the artifacts.
    Design {
        /// The surface mesh (OBJ, STL, PLY, glTF/GLB).
        #[arg(required_unless_present = "tube", conflicts_with = "tube")]
        input: Option<PathBuf>,
        /// A tube description instead of a mesh: {"centreline_mm": [[x, y, z], ...],
        /// "radius_mm": [r, ...]} with optional "ends" and "segments_around".
        #[arg(long)]
        tube: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        params: ParamFlags,
        #[arg(long, env = "AUXETIC_FACES_MAX", default_value_t = 2_000_000)]
        faces_max: usize,
    },
}

#[derive(Subcommand)]
enum KeysCommand {
    /// Create an API key for a tenant (created if new); prints the key alone on stdout.
    Create {
        #[arg(long)]
        tenant: String,
        #[command(flatten)]
        store: StoreArgs,
    },
}

#[derive(Subcommand)]
enum TenantsCommand {
    /// Set (or with no --url clear) the tenant's webhook URL; prints the tenant's `whsec_` signing secret on stdout.
    Webhook {
        #[arg(long)]
        tenant: String,
        #[arg(long)]
        url: Option<String>,
        #[command(flatten)]
        store: StoreArgs,
        #[command(flatten)]
        webhooks: WebhookArgs,
    },
}

fn init_tracing() {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Logs go to stderr: stdout carries command output (keys, JSON lines).
    if std::io::stderr().is_terminal() {
        tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .init();
    } else {
        tracing_subscriber::fmt()
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .with_env_filter(filter)
            .with_writer(std::io::stderr)
            .init();
    }
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    init_tracing();
    let result: anyhow::Result<i32> = match cli.command {
        Command::Analyze {
            input,
            out,
            params,
            faces_max,
        } => local::analyze(&input, out.as_deref(), &params, faces_max).map(|e| e.code()),
        Command::Design {
            input,
            tube,
            out,
            params,
            faces_max,
        } => match (input, tube) {
            (_, Some(tube)) => {
                let input = local::InputFile::Tube(tube);
                local::design(&input, &out, &params, faces_max).map(|e| e.code())
            }
            (Some(mesh), None) => {
                let input = local::InputFile::Mesh(mesh);
                local::design(&input, &out, &params, faces_max).map(|e| e.code())
            }
            // clap requires one of the two; say so rather than assume it.
            (None, None) => Err(anyhow::anyhow!("give a mesh file or --tube FILE")),
        },
        Command::Example {
            name,
            list,
            triangulation,
            out,
        } => {
            local::example(name.as_deref(), list, &triangulation, out.as_deref()).map(|e| e.code())
        }
        command => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(anyhow::Error::from)
            .and_then(|rt| {
                rt.block_on(async move {
                    match command {
                        Command::Serve { store, api, worker } => {
                            app::serve(store, api, worker).await
                        }
                        Command::Worker { store, worker } => app::work(store, worker).await,
                        Command::Migrate { store } => app::migrate(store).await,
                        Command::Keys {
                            command: KeysCommand::Create { tenant, store },
                        } => app::create_key(store, &tenant).await,
                        Command::Tenants {
                            command:
                                TenantsCommand::Webhook {
                                    tenant,
                                    url,
                                    store,
                                    webhooks,
                                },
                        } => {
                            app::set_webhook(store, &tenant, url.as_deref(), webhooks.policy())
                                .await
                        }
                        Command::Analyze { .. }
                        | Command::Design { .. }
                        | Command::Example { .. } => Ok(()),
                    }
                })
                .map(|()| 0)
            }),
    };
    match result {
        Ok(code) => std::process::ExitCode::from(code as u8),
        Err(e) => {
            eprintln!("auxetic: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
