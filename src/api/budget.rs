//! Response budgets: the work one response may do, counted in points (a trajectory's
//! samples, an upload's rows, the stored points a figure or a comparison reads), summed over
//! everything the response holds — every angle, every source — never per part. A request
//! that would pass the budget (`Limits::max_response_points`, `serve
//! --max-response-points`) is refused before any of the work with a 422 that names the
//! parameter which sets the size, what was asked and the budget ([`check`]).
//!
//! Bodies that may be large are streamed: [`blocking_body`] runs the writer on the blocking
//! pool (never on the async runtime) and hands its output to the client in chunks through a
//! bounded channel, so memory stays at a few chunks whatever the size, and a client that
//! leaves stops the writer.

use std::io::{self, Write};

use axum::body::{Body, Bytes};
use tokio::sync::mpsc;

use super::error::ApiError;

/// Default budget, points per response (docs/api.md#response-budgets).
pub const DEFAULT_POINTS: u64 = 5_000_000;

/// Bytes per streamed chunk.
const CHUNK: usize = 64 * 1024;
/// Chunks in flight between the writer and the client.
const CHUNKS_IN_FLIGHT: usize = 4;

/// Refuse a response of `asked` points above `budget`: the 422 names `field` (the
/// parameter that sets the size) and says what was asked (`what`: how the count is made).
pub fn check(field: &str, asked: u64, budget: u64, what: &str) -> Result<(), ApiError> {
    if asked <= budget {
        return Ok(());
    }
    Err(ApiError::OverBudget {
        field: field.to_string(),
        message: format!(
            "the response would hold {asked} points ({what}); one response may hold at most \
             {budget} (the server's --max-response-points): ask for less with {field}"
        ),
    })
}

/// A body written by `write` on the blocking pool, streamed as it is written. An error of
/// `write` ends the body early (the client sees a truncated transfer and can retry); the
/// writer gets `BrokenPipe` once the client has gone.
pub fn blocking_body<F>(write: F) -> Body
where
    F: FnOnce(&mut dyn Write) -> io::Result<()> + Send + 'static,
{
    let (tx, rx) = mpsc::channel::<Result<Bytes, io::Error>>(CHUNKS_IN_FLIGHT);
    tokio::task::spawn_blocking(move || {
        let mut out = ChunkWriter {
            tx: tx.clone(),
            buf: Vec::with_capacity(CHUNK),
        };
        let written = write(&mut out).and_then(|()| out.flush());
        if let Err(e) = written
            && e.kind() != io::ErrorKind::BrokenPipe
        {
            tracing::warn!(error = %e, "writing a streamed response failed");
            let _ = tx.blocking_send(Err(e));
        }
    });
    Body::from_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
}

/// Buffers writes into chunks and sends each full one to the client (waiting while the
/// channel is full: the writer goes at the client's pace).
struct ChunkWriter {
    tx: mpsc::Sender<Result<Bytes, io::Error>>,
    buf: Vec<u8>,
}

impl ChunkWriter {
    fn send(&mut self) -> io::Result<()> {
        if self.buf.is_empty() {
            return Ok(());
        }
        let chunk = std::mem::replace(&mut self.buf, Vec::with_capacity(CHUNK));
        self.tx
            .blocking_send(Ok(Bytes::from(chunk)))
            .map_err(|_| io::Error::new(io::ErrorKind::BrokenPipe, "the client has gone"))
    }
}

impl Write for ChunkWriter {
    fn write(&mut self, data: &[u8]) -> io::Result<usize> {
        self.buf.extend_from_slice(data);
        if self.buf.len() >= CHUNK {
            self.send()?;
        }
        Ok(data.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        self.send()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_is_a_total_and_the_refusal_says_it() {
        assert!(check("dt_s", 10, 10, "x").is_ok());
        match check("dt_s", 11, 10, "3601 angles × 20001 samples") {
            Err(ApiError::OverBudget { field, message }) => {
                assert_eq!(field, "dt_s");
                assert!(message.contains("11 points"), "{message}");
                assert!(message.contains("at most 10"), "{message}");
                assert!(message.contains("3601 angles"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }
}
