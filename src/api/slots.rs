//! Open streams (WebSocket and server-sent events) per token and per lab, capped: a stream
//! holds a file descriptor and a task for as long as the client likes, so the request rate
//! limit (which counts opens) does not bound them. A slot is taken before the stream is
//! answered and given back when the stream ends, however it ends (the guard's drop).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use super::error::ApiError;

/// The counts of open streams.
#[derive(Debug, Default)]
pub struct StreamSlots {
    open: Mutex<Counts>,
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
            // Streams end when their clients leave; there is no schedule to announce.
            retry_after_s: 10,
        };
        if t >= per_token {
            return Err(refuse(format!(
                "this token has {t} streams open, its limit is {per_token} \
                 (serve --max-streams-per-token); close one first"
            )));
        }
        if l >= per_lab {
            return Err(refuse(format!(
                "the lab {lab} has {l} streams open, its limit is {per_lab} \
                 (serve --max-streams-per-lab); close one first"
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
}
