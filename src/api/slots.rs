//! Open streams (WebSocket and server-sent events) per token and per lab, capped: a stream
//! holds a file descriptor and a task for as long as the client likes, so the request rate
//! limit (which counts opens) does not bound them. A slot is taken before the stream is
//! answered and given back when the stream ends, however it ends (the guard's drop).
//!
//! Heavy reads (series, polar grids, comparisons, trajectories, figures, file exports) are
//! counted the same way per token: each may hold a core and hundreds of MB until its body
//! is sent, so a few at once from one token would starve everyone else. Their slot is held
//! by the response body ([`hold_until_sent`]).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::error::ApiError;

/// The counts of open streams (or of heavy reads being answered).
#[derive(Debug, Default)]
pub struct StreamSlots {
    open: Mutex<Counts>,
    kind: Kind,
}

/// What the slots count (what a refusal names).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
enum Kind {
    #[default]
    Streams,
    HeavyReads,
}

#[derive(Debug, Default)]
struct Counts {
    by_token: HashMap<String, usize>,
    by_lab: HashMap<String, usize>,
}

/// One open stream's slot; dropping it frees the slot.
#[derive(Debug)]
pub struct StreamSlot {
    slots: Arc<StreamSlots>,
    token: String,
    lab: String,
}

impl StreamSlots {
    /// Slots of heavy reads (capped per token only).
    pub fn heavy_reads() -> StreamSlots {
        StreamSlots {
            kind: Kind::HeavyReads,
            ..StreamSlots::default()
        }
    }

    /// Take a slot for a stream of `lab` opened with `token` (the single-user mode passes
    /// the lab's name), or a 429 naming the cap that is reached.
    pub fn take(
        self: &Arc<Self>,
        lab: &str,
        token: &str,
        per_token: usize,
        per_lab: usize,
    ) -> Result<StreamSlot, ApiError> {
        let mut open = self.open.lock().unwrap_or_else(|p| p.into_inner());
        let t = open.by_token.get(token).copied().unwrap_or(0);
        let l = open.by_lab.get(lab).copied().unwrap_or(0);
        let refuse = |message: String| ApiError::TooManyRequests {
            message,
            // Streams end when their clients leave; there is no schedule to announce. A
            // heavy read ends within the request timeout, most within seconds.
            retry_after_s: if self.kind == Kind::Streams { 10 } else { 2 },
        };
        let (what, token_flag, lab_flag, close) = match self.kind {
            Kind::Streams => (
                "streams open",
                "--max-streams-per-token",
                "--max-streams-per-lab",
                "close one first",
            ),
            Kind::HeavyReads => (
                "heavy reads (series, polar, compare, trajectory, figures, exports) being answered",
                "--max-heavy-reads-per-token",
                "",
                "wait for one to end",
            ),
        };
        if t >= per_token {
            return Err(refuse(format!(
                "this token has {t} {what}, its limit is {per_token} (serve {token_flag}); {close}"
            )));
        }
        if l >= per_lab {
            return Err(refuse(format!(
                "the lab {lab} has {l} {what}, its limit is {per_lab} (serve {lab_flag}); {close}"
            )));
        }
        *open.by_token.entry(token.to_string()).or_default() += 1;
        *open.by_lab.entry(lab.to_string()).or_default() += 1;
        Ok(StreamSlot {
            slots: self.clone(),
            token: token.to_string(),
            lab: lab.to_string(),
        })
    }
}

/// `response` with `slot` held until its body has been sent (or the client has gone).
pub fn hold_until_sent(
    response: axum::response::Response,
    slot: StreamSlot,
) -> axum::response::Response {
    use futures_util::StreamExt;
    let (parts, body) = response.into_parts();
    let body = body.into_data_stream().map(move |chunk| {
        let _held = &slot;
        chunk
    });
    axum::response::Response::from_parts(parts, axum::body::Body::from_stream(body))
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        let mut guard = self.slots.open.lock().unwrap_or_else(|p| p.into_inner());
        let open = &mut *guard;
        for (map, key) in [
            (&mut open.by_token, &self.token),
            (&mut open.by_lab, &self.lab),
        ] {
            if let Some(n) = map.get_mut(key) {
                *n -= 1;
                if *n == 0 {
                    map.remove(key);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slots_are_capped_per_token_and_lab_and_come_back_on_drop() {
        let slots = Arc::new(StreamSlots::default());
        let a1 = slots.take("a", "t1", 2, 3).unwrap();
        let _a2 = slots.take("a", "t1", 2, 3).unwrap();
        assert!(slots.take("a", "t1", 2, 3).is_err());
        let _a3 = slots.take("a", "t2", 2, 3).unwrap();
        assert!(slots.take("a", "t3", 2, 3).is_err());
        assert!(slots.take("b", "t4", 2, 3).is_ok());
        drop(a1);
        assert!(slots.take("a", "t3", 2, 3).is_ok());
    }

    #[tokio::test]
    async fn a_heavy_reads_slot_is_held_until_its_body_is_sent() {
        let slots = Arc::new(StreamSlots::heavy_reads());
        let slot = slots.take("a", "t1", 1, usize::MAX).unwrap();
        let response = hold_until_sent(axum::response::Response::new("grid".into()), slot);
        match slots.take("a", "t1", 1, usize::MAX) {
            Err(ApiError::TooManyRequests { message, .. }) => {
                assert!(message.contains("--max-heavy-reads-per-token"), "{message}")
            }
            other => panic!("{other:?}"),
        }
        let body = axum::body::to_bytes(response.into_body(), 1 << 10)
            .await
            .unwrap();
        assert_eq!(&body[..], b"grid");
        assert!(slots.take("a", "t1", 1, usize::MAX).is_ok());
    }
}
