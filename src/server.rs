//! `shearlab serve`: opens the store, starts the queue and the HTTP API, and shuts both
//! down gracefully on SIGINT/SIGTERM (or when the given future resolves, in tests).

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tracing::info;

use crate::api::auth::AuthMode;
use crate::api::{self, AppState, Limits, Metrics};
use crate::queue::{Hub, Queue, QueueConfig};
use crate::store::{Store, StoreError, StoreOptions};

/// Everything `serve` can be told (CLI flags or `SHEARLAB_*` environment variables).
#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    /// `sqlite://path/file.db`; file and folder are created and migrated at start.
    pub db: String,
    pub queue: QueueConfig,
    pub limits: Limits,
    /// Tokens, or the single-user mode (loopback only).
    pub auth: AuthMode,
    /// How the store is opened (`--max-db-pages`).
    pub store: StoreOptions,
}

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(
        "refusing to serve on {0} without authentication: anyone who can reach the address could \
         read and delete the lab's data. Bind a loopback address (127.0.0.1, ::1), or pass \
         `--auth token` and give people tokens (`shearlab admin create-token`)"
    )]
    OpenOnNetwork(SocketAddr),
    #[error("cannot serve on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
}

/// Run until `shutdown` resolves; `ready` gets the bound address (port 0 picks one).
pub async fn run(
    config: ServerConfig,
    ready: impl FnOnce(SocketAddr),
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    if config.auth == AuthMode::None && !config.addr.ip().is_loopback() {
        return Err(ServerError::OpenOnNetwork(config.addr));
    }
    // One server per database (store::serving): refused before anything is opened.
    let serving = crate::store::serving::claim(&config.db, &config.addr.to_string())?.map(Arc::new);
    let announced = serving.clone();
    let ready = move |addr: SocketAddr| {
        if let Some(lock) = &announced {
            lock.announce(&addr.to_string());
        }
        ready(addr);
    };
    let store = Store::open_with(&config.db, config.store).await?;
    // Uploads a crash interrupted while they were staged leave nothing behind.
    let removed = store.remove_staged_uploads().await?;
    if removed > 0 {
        info!(
            removed,
            "removed the staged rows of uploads interrupted by a stop"
        );
    }
    // /healthz tells a full store from the first request (store::health).
    if let Some(failure) = store.verify_writes().await {
        tracing::error!(%failure, "the store does not take writes");
    }
    // Connections stay below the file limit, raised first to the hard limit where allowed.
    let files = api::listener::file_limit();
    let max_connections =
        api::listener::connection_total(config.limits.connections.total, files.map(|f| f.0));
    if let Some(asked) = config.limits.connections.total
        && asked > max_connections
    {
        tracing::warn!(
            asked,
            max_connections,
            "--max-connections lowered to the file limit less the descriptors kept for the store"
        );
    }
    info!(
        file_limit = ?files.map(|f| f.0),
        hard_file_limit = ?files.map(|f| f.1),
        max_connections,
        per_peer = config.limits.connections.per_peer,
        "connection limits"
    );
    let hub = Arc::new(Hub::default());
    let queue = Queue::start(store.clone(), hub.clone(), config.queue.clone());
    let (close_streams, closing) = tokio::sync::watch::channel(false);
    let state = AppState {
        closing,
        store,
        hub,
        queue: queue.handle(),
        metrics: Arc::new(Metrics::default()),
        limits: config.limits.clone(),
        auth: config.auth,
        limiter: Arc::new(crate::auth::RateLimiter::default()),
        streams: Arc::default(),
        heavy_reads: Arc::new(crate::api::slots::StreamSlots::heavy_reads()),
    };
    let pool = state.store.pool().clone();
    info!(db = %config.db, workers = config.queue.workers, auth = ?config.auth, "starting");
    // At the signal: stop claiming at once (the grace period then starts from the drain).
    let handle = queue.handle();
    let shutdown = async move {
        shutdown.await;
        handle.stop_claiming();
    };
    let served = api::serve(
        state,
        config.addr,
        ready,
        shutdown,
        close_streams,
        max_connections,
    )
    .await;
    info!("stopping: finishing or releasing running jobs");
    queue.shutdown().await;
    // The serving lock is a lock on the database file: it is released only once SQLite has
    // closed its own descriptors of that file (store::serving).
    pool.close().await;
    drop(serving);
    served.map_err(|source| ServerError::Bind {
        addr: config.addr,
        source,
    })
}

/// Resolves on SIGINT or SIGTERM.
pub async fn signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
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
}

/// Durations from whole seconds (CLI and environment).
pub fn seconds(s: u64) -> Duration {
    Duration::from_secs(s)
}
