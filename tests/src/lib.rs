//! End-to-end test harness: the real `auxetic` binary as a child process on a random port, a
//! server with its own data directory and API client, and the generated test meshes.
//!
//! The binary is the one Cargo builds for the workspace's tests (`<target>/<profile>/auxetic`,
//! next to the test executable's `deps/` folder; `cargo nextest run --workspace` builds it
//! because the server package has integration tests). `AUXETIC_BIN` overrides the path.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;

/// The path of the `auxetic` binary under test.
pub fn auxetic_bin() -> PathBuf {
    if let Some(path) = std::env::var_os("AUXETIC_BIN") {
        return PathBuf::from(path);
    }
    let exe = std::env::current_exe().expect("the test executable has a path");
    // <target>/<profile>/deps/<test>-<hash>: the binary is <target>/<profile>/auxetic.
    let path = exe
        .parent()
        .and_then(Path::parent)
        .map(|dir| dir.join(format!("auxetic{}", std::env::consts::EXE_SUFFIX)))
        .expect("the test executable lies in <target>/<profile>/deps");
    assert!(
        path.exists(),
        "{} does not exist: run the workspace's tests (`cargo nextest run --workspace`, which \
         builds it) or build it with `cargo build -p server --bin auxetic --profile test`, or \
         set AUXETIC_BIN",
        path.display()
    );
    path
}

/// Parameters small enough for a job to finish in about a second.
pub fn small_params() -> api::DesignParams {
    api::DesignParams {
        triangles_target: Some(200),
        ..api::DesignParams::default()
    }
}

/// Submits the small dome with `small_params` and no options.
/// Asserts that the client's tenant has no jobs (none left behind, or none ever stored).
pub async fn assert_no_jobs(client: &api::Client) {
    let jobs = client.list_jobs(None, None, None).await.unwrap().jobs;
    assert!(jobs.is_empty(), "the tenant still has {} jobs", jobs.len());
}

pub async fn submit_dome(client: &api::Client) -> api::Job {
    client
        .submit(
            dome_obj(),
            "dome.obj",
            Some(&small_params()),
            &api::SubmitOptions::default(),
        )
        .await
        .expect("the dome is accepted")
}

/// The OBJ text of a small paraboloid dome, the surface the end-to-end tests design.
pub fn dome_obj() -> Vec<u8> {
    let mesh = solver::corpus::paraboloid_dome(50.0, 15.0, 8);
    solver::input::formats::obj_bytes(&mesh.positions, &mesh.faces)
}

/// The OBJ text of a hemisphere: its conformal scale ratio is 2, beyond the default limit 1.8.
/// A closed sphere of radius 40 mm (an icosahedral geodesic sphere of 320 faces).
pub fn sphere_obj() -> Vec<u8> {
    let mesh = solver::corpus::geodesic_sphere(40.0, solver::corpus::Solid::Icosahedron, 4);
    solver::input::formats::obj_bytes(&mesh.positions, &mesh.faces)
}

pub fn hemisphere_obj() -> Vec<u8> {
    let mesh = solver::corpus::sphere_cap(40.0, std::f64::consts::FRAC_PI_2, 8);
    solver::input::formats::obj_bytes(&mesh.positions, &mesh.faces)
}

/// One `auxetic` child process whose stderr is collected line by line.
pub struct Process {
    pub child: Child,
    pub lines: Arc<Mutex<Vec<String>>>,
    listening: mpsc::Receiver<String>,
}

impl Process {
    /// Starts `auxetic ARGS` with `envs`; stderr is drained on a thread (so the child never blocks).
    pub fn start(args: &[&str], envs: &[(&str, String)]) -> Process {
        let mut command = Command::new(auxetic_bin());
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .env("RUST_LOG", "info");
        for (k, v) in envs {
            command.env(k, v);
        }
        let mut child = command.spawn().expect("cannot start auxetic");
        let stderr = child.stderr.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let (tx, listening) = mpsc::channel();
        let sink = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(url) = line.strip_prefix("auxetic: listening on ") {
                    let _ = tx.send(url.trim().to_string());
                }
                if std::env::var_os("AUXETIC_TEST_ECHO").is_some() {
                    eprintln!("[child] {line}");
                }
                sink.lock().unwrap().push(line);
            }
        });
        Process {
            child,
            lines,
            listening,
        }
    }

    /// The base URL once the server listens.
    pub fn base_url(&self) -> String {
        self.listening
            .recv_timeout(Duration::from_secs(60))
            .unwrap_or_else(|_| {
                panic!(
                    "the server did not start:\n{}",
                    self.lines.lock().unwrap().join("\n")
                )
            })
    }

    /// `http://ADDR/metrics` of a server started with `--metrics-addr` (it prints that
    /// address before it listens for the API, so call this after `base_url`).
    pub fn metrics_url(&self) -> Option<String> {
        let lines = self.lines.lock().unwrap();
        lines
            .iter()
            .find_map(|l| l.strip_prefix("auxetic: metrics on "))
            .map(|url| format!("{}/metrics", url.trim()))
    }

    /// The initial API key the server printed on first start.
    pub fn initial_key(&self) -> String {
        self.printed_key().expect("no initial key printed")
    }

    fn printed_key(&self) -> Option<String> {
        let lines = self.lines.lock().unwrap();
        lines
            .iter()
            .find_map(|l| l.strip_prefix("AUXETIC_API_KEY="))
            .map(str::to_string)
    }

    /// (job id, attempt) of every attempt this process started, read from its JSON logs.
    pub fn attempts_started(&self) -> Vec<(String, i64)> {
        let lines = self.lines.lock().unwrap();
        lines
            .iter()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter(|v| v["fields"]["message"] == "attempt started")
            .map(|v| {
                (
                    v["span"]["job_id"].as_str().unwrap_or("").to_string(),
                    v["span"]["attempt"].as_i64().unwrap_or(-1),
                )
            })
            .collect()
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGTERM and waits for a clean exit.
    pub fn terminate(&mut self) -> std::process::ExitStatus {
        self.send_sigterm();
        self.child.wait().unwrap()
    }

    /// Sends SIGTERM and returns at once: the process drains while the test watches it.
    pub fn send_sigterm(&self) {
        let _ = Command::new("kill")
            .arg("-TERM")
            .arg(self.child.id().to_string())
            .status();
    }

    /// The exit status once the process has ended, waiting at most `timeout`.
    pub fn exit_status_within(&mut self, timeout: Duration) -> Option<std::process::ExitStatus> {
        let start = std::time::Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            if start.elapsed() > timeout {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A running `auxetic serve` with its own data directory and the client of its initial key.
pub struct Server {
    pub process: Process,
    pub base_url: String,
    pub key: String,
    pub data_dir: PathBuf,
    pub client: api::Client,
    _dir: Option<tempfile::TempDir>,
}

/// Environment shared by every test server: short leases and polls so tests are quick.
pub fn fast_env() -> Vec<(&'static str, String)> {
    vec![
        ("AUXETIC_LEASE_MS", "1500".into()),
        ("AUXETIC_POLL_MS", "100".into()),
        ("AUXETIC_SSE_POLL_MS", "100".into()),
        ("AUXETIC_RETRY_BASE_MS", "100".into()),
        ("AUXETIC_SHUTDOWN_GRACE_S", "5".into()),
        // Tests that stop a server wait for its exit; the drain window has a test of its own.
        ("AUXETIC_SHUTDOWN_DRAIN_S", "0".into()),
        ("AUXETIC_WEBHOOK_POLL_MS", "100".into()),
    ]
}

impl Server {
    pub fn start(extra_args: &[&str], extra_env: &[(&str, String)]) -> Server {
        let dir = tempfile::tempdir().unwrap();
        let data_dir = dir.path().to_path_buf();
        let mut server = Server::start_in(&data_dir, extra_args, extra_env);
        server._dir = Some(dir);
        server
    }

    pub fn start_in(data_dir: &Path, extra_args: &[&str], extra_env: &[(&str, String)]) -> Server {
        let mut args = vec![
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            data_dir.to_str().unwrap(),
        ];
        args.extend_from_slice(extra_args);
        let mut env = fast_env();
        env.extend(extra_env.iter().cloned());
        let process = Process::start(&args, &env);
        let base_url = process.base_url();
        // A restart on the same data prints no key: the first start wrote it to the data dir.
        let key = process.printed_key().unwrap_or_else(|| {
            std::fs::read_to_string(data_dir.join("initial-api-key"))
                .expect("no initial key printed or written")
                .trim()
                .to_string()
        });
        let client = api::Client::new(base_url.clone(), Some(key.clone()));
        Server {
            process,
            base_url,
            key,
            data_dir: data_dir.to_path_buf(),
            client,
            _dir: None,
        }
    }

    /// A key of another tenant, made with `auxetic keys create` on the same stores.
    pub fn key_for(&self, tenant: &str, extra_args: &[&str]) -> String {
        let mut args = vec![
            "keys",
            "create",
            "--tenant",
            tenant,
            "--data-dir",
            self.data_dir.to_str().unwrap(),
        ];
        args.extend_from_slice(extra_args);
        let out = Command::new(auxetic_bin()).args(&args).output().unwrap();
        assert!(
            out.status.success(),
            "keys create failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let key = String::from_utf8(out.stdout).unwrap();
        assert_eq!(key.lines().count(), 1, "keys create prints the key alone");
        key.trim().to_string()
    }
}
