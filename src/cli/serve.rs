//! `shearlab serve`: the HTTP API, queue and worker pool on a SQLite store, logging to stderr.

use std::io::{self, IsTerminal, Write};
use std::process::ExitCode;

use shearlab::server::{self, ServerConfig};

use super::EXIT_FAILURE;

pub fn serve(config: ServerConfig) -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=info".into()),
        )
        .with_writer(io::stderr)
        .with_ansi(io::stderr().is_terminal())
        .init();
    let runtime = match super::runtime() {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    let result = runtime.block_on(server::run(
        config,
        |addr| {
            // Machine-readable: tests and scripts read the bound address from here.
            println!("listening on http://{addr}");
            let _ = io::stdout().flush();
        },
        server::signal(),
    ));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(EXIT_FAILURE)
        }
    }
}
