//! Helpers for black-box tests of `shearlab serve`: an in-process server on port 0 with a
//! temporary database, or the real binary as a child process.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::{Value, json};
use tokio::sync::oneshot;

use shearlab::api::Limits;
use shearlab::api::auth::AuthMode;
use shearlab::queue::QueueConfig;
use shearlab::server::{self, ServerConfig};

pub struct Server {
    pub base: String,
    pub addr: SocketAddr,
    pub dir: tempfile::TempDir,
    stop: Option<oneshot::Sender<()>>,
    task: Option<tokio::task::JoinHandle<()>>,
    pub http: reqwest::Client,
}

impl Server {
    pub async fn start(workers: usize) -> Server {
        Server::start_with(workers, AuthMode::None).await
    }

    /// A server in the given authentication mode.
    pub async fn start_with(workers: usize, auth: AuthMode) -> Server {
        Server::start_limited(workers, auth, Server::limits()).await
    }

    /// The request limits of test servers (a small body limit).
    pub fn limits() -> Limits {
        Limits {
            body_bytes: 64 * 1024,
            ..Limits::default()
        }
    }

    /// A server with the given limits.
    pub async fn start_limited(workers: usize, auth: AuthMode, limits: Limits) -> Server {
        let dir = tempfile::tempdir().unwrap();
        let db = format!("sqlite://{}/lab/shearlab.db", dir.path().display());
        let (stop, stopped) = oneshot::channel::<()>();
        let (ready_tx, ready_rx) = oneshot::channel();
        let config = ServerConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            db,
            queue: QueueConfig {
                workers,
                lease: Duration::from_secs(3),
                grace: Duration::from_secs(5),
                executor: Default::default(),
                ..Default::default()
            },
            limits,
            auth,
            store: Default::default(),
        };
        let task = tokio::spawn(async move {
            server::run(
                config,
                move |addr| {
                    let _ = ready_tx.send(addr);
                },
                async move {
                    let _ = stopped.await;
                },
            )
            .await
            .expect("server runs");
        });
        let addr = ready_rx.await.expect("server starts");
        Server {
            base: format!("http://{addr}"),
            addr,
            dir,
            stop: Some(stop),
            task: Some(task),
            http: reqwest::Client::new(),
        }
    }

    pub async fn stop(mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }

    /// The URL of its database (for tests that open the store beside the server).
    pub fn db(&self) -> String {
        format!("sqlite://{}/lab/shearlab.db", self.dir.path().display())
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// POST with no body.
    pub async fn post(&self, path: &str) -> reqwest::Response {
        self.http.post(self.url(path)).send().await.unwrap()
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.http.get(self.url(path)).send().await.unwrap()
    }

    pub async fn delete(&self, path: &str) -> reqwest::Response {
        self.http.delete(self.url(path)).send().await.unwrap()
    }

    pub async fn submit(&self, spec: &Value) -> Value {
        let r = self
            .http
            .post(self.url("/api/v1/jobs?dedup=false"))
            .json(spec)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201, "{:?}", r.text().await);
        r.json().await.unwrap()
    }

    pub async fn job(&self, id: &str) -> Value {
        self.http
            .get(self.url(&format!("/api/v1/jobs/{id}")))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    /// Poll until the job is in a terminal status.
    pub async fn wait(&self, id: &str) -> Value {
        wait_for(&self.http, &self.base, id).await
    }

    pub async fn series_csv(&self, id: &str) -> String {
        let r = self
            .http
            .get(self.url(&format!("/api/v1/jobs/{id}/series")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        r.text().await.unwrap()
    }
}

/// GET a URL's body as text.
/// Submit `spec` to the server at `base` (201 expected); the new job's id.
pub async fn submit_to(http: &reqwest::Client, base: &str, spec: &Value) -> String {
    let r = http
        .post(format!("{base}/api/v1/jobs?dedup=false"))
        .json(spec)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

pub async fn get_json(http: &reqwest::Client, url: String) -> Value {
    http.get(url).send().await.unwrap().json().await.unwrap()
}

pub async fn text(http: &reqwest::Client, url: String) -> String {
    http.get(url).send().await.unwrap().text().await.unwrap()
}

pub async fn wait_for(http: &reqwest::Client, base: &str, id: &str) -> Value {
    for _ in 0..1200 {
        let job: Value = http
            .get(format!("{base}/api/v1/jobs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("job {id} did not finish");
}

/// A GW sweep with `angles` angles and `points` strains each (plus 0⁺).
pub fn sweep(angles: usize, points: u64) -> Value {
    let thetas: Vec<f64> = (0..angles)
        .map(|k| -180.0 + 360.0 * k as f64 / angles as f64)
        .collect();
    json!({"kind": "gw", "phi": 0.5, "label": "test sweep", "tags": ["test"],
        "protocol": {"theta_deg": thetas, "strain": 5.0},
        "output": {"points": points}})
}

/// `shearlab run` on a spec: the CLI's CSV.
pub fn cli_csv(spec: &Value) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("job.json");
    std::fs::write(&path, spec.to_string()).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .arg("run")
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap()
}

/// The real binary serving a file database, as a child process.
pub struct ServeProcess {
    pub child: Child,
    pub base: String,
}

pub fn spawn_serve(db: &str, lease_secs: u64) -> ServeProcess {
    spawn_serve_env(db, lease_secs, &[])
}

/// [`spawn_serve`] with extra environment (`SHEARLAB_…` settings).
pub fn spawn_serve_env(db: &str, lease_secs: u64, env: &[(&str, &str)]) -> ServeProcess {
    let mut child = Command::new(env!("CARGO_BIN_EXE_shearlab"))
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db,
            "--workers",
            "1",
        ])
        .env("SHEARLAB_LEASE_SECS", lease_secs.to_string())
        .env("RUST_LOG", "warn")
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let base = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    ServeProcess { child, base }
}
