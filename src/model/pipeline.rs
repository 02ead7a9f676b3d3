//! Items worked on in parallel and handed over in order, as soon as each and all before it are
//! done, with a bounded number held: the streaming form of a model job (its angles solved and
//! written out while later ones are still being solved, never all of them in memory).
//!
//! The calling thread takes part: it hands over the next item when that one is done and
//! otherwise works on the next unclaimed one, so the pipeline cannot deadlock whatever the
//! pool (a pool of one thread, a call from inside the pool), as long as `work` does not
//! itself wait on the pool (a `rayon::join` inside it could pick up a queued helper, which
//! would then block under it); `take` (not `Send`: a writer, a sink) always runs on the
//! calling thread. A panic in `work` or `take` on any thread ends the pipeline and goes on
//! from the calling thread. Helpers are rayon jobs, one fewer than
//! the pool has threads, so the work uses as many threads as the pool is sized for.

use std::ops::ControlFlow;
use std::sync::{Condvar, Mutex};

/// What the threads share: the next item to claim, the results waiting to be handed over,
/// how far the hand-over has got, and whether it stopped.
struct Shared<R> {
    next: usize,
    done: Vec<Option<R>>,
    handed: usize,
    stopped: bool,
    /// A helper's `work` panicked: its item will never be done, so the hand-over ends and
    /// the panic goes on from this thread.
    panic: Option<Box<dyn std::any::Any + Send>>,
}

/// `work(i)` for every `i` in `0..items`, on the rayon pool and this thread, each result
/// given to `take(i, result)` on this thread in the order of `i`. At most `ahead` items are
/// claimed beyond the last one handed over (at least one), which bounds what is held.
/// `take` returning `Break` stops the pipeline: nothing more is claimed or handed over.
/// Returns true if `take` stopped it.
pub fn in_order<R: Send>(
    items: usize,
    ahead: usize,
    work: &(dyn Fn(usize) -> R + Sync),
    take: &mut dyn FnMut(usize, R) -> ControlFlow<()>,
) -> bool {
    let ahead = ahead.max(1);
    let shared = Mutex::new(Shared {
        next: 0,
        done: (0..items).map(|_| None).collect(),
        handed: 0,
        stopped: false,
        panic: None,
    });
    let changed = Condvar::new();
    let helpers = rayon::current_num_threads().saturating_sub(1).min(items);
    let lock = || {
        shared
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    };
    // The next item to work on, or `None` when there is none to claim now. `wait`: block
    // until one may be claimed (a helper) rather than return (this thread, which has
    // results to hand over instead).
    let claim = |wait: bool| -> Option<usize> {
        let mut s = lock();
        loop {
            if s.stopped || s.next >= items {
                return None;
            }
            if s.next < s.handed + ahead {
                s.next += 1;
                return Some(s.next - 1);
            }
            if !wait {
                return None;
            }
            s = changed.wait(s).unwrap_or_else(|p| p.into_inner());
        }
    };
    let finish = |i: usize, r: R| {
        lock().done[i] = Some(r);
        changed.notify_all();
    };
    let mut stopped = false;
    rayon::in_place_scope(|scope| {
        for _ in 0..helpers {
            scope.spawn(|_| {
                while let Some(i) = claim(true) {
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(i)));
                    match result {
                        Ok(r) => finish(i, r),
                        Err(panic) => {
                            let mut s = lock();
                            s.panic = Some(panic);
                            s.stopped = true;
                            drop(s);
                            changed.notify_all();
                            return;
                        }
                    }
                }
            });
        }
        // However this thread leaves the hand-over (its end, a stop, a panic in `work` or
        // `take`), the helpers blocked in `claim` must see it, or the scope waits for them
        // forever.
        let _release = StopOnDrop {
            shared: &shared,
            changed: &changed,
        };
        let mut handed = 0;
        while handed < items {
            let ready = {
                let mut s = lock();
                s.done[handed].take()
            };
            match ready {
                Some(r) => {
                    stopped = take(handed, r).is_break();
                    handed += 1;
                    let mut s = lock();
                    s.handed = handed;
                    s.stopped = stopped;
                    drop(s);
                    changed.notify_all();
                    if stopped {
                        break;
                    }
                }
                None => match claim(false) {
                    Some(i) => finish(i, work(i)),
                    None => {
                        // The item is being worked on by a helper: wait for it.
                        let mut s = lock();
                        while s.done[handed].is_none() && s.panic.is_none() {
                            s = changed.wait(s).unwrap_or_else(|p| p.into_inner());
                        }
                        if s.panic.is_some() {
                            break;
                        }
                    }
                },
            }
        }
    });
    // A helper's panic goes on from here, also when `take` had stopped the hand-over first.
    let panic = lock().panic.take();
    if let Some(panic) = panic {
        std::panic::resume_unwind(panic);
    }
    stopped
}

/// Marks the pipeline stopped and wakes every waiting helper when dropped.
struct StopOnDrop<'a, R> {
    shared: &'a Mutex<Shared<R>>,
    changed: &'a Condvar,
}

impl<R> Drop for StopOnDrop<'_, R> {
    fn drop(&mut self) {
        let mut s = self.shared.lock().unwrap_or_else(|p| p.into_inner());
        s.stopped = true;
        drop(s);
        self.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The items come in order with their own results, whatever the pool's size and the
    /// bound, and no more than the bound are ever claimed ahead of the hand-over.
    #[test]
    fn every_item_is_handed_over_once_in_order() {
        for threads in [1, 2, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for ahead in [1, 2, 3, 50] {
                for items in [0, 1, 2, 7, 40] {
                    let claimed_ahead = std::sync::atomic::AtomicUsize::new(0);
                    let handed_so_far = std::sync::atomic::AtomicUsize::new(0);
                    let mut seen = Vec::new();
                    let work = |i: usize| {
                        use std::sync::atomic::Ordering::SeqCst;
                        let lead = i + 1 - handed_so_far.load(SeqCst).min(i + 1);
                        claimed_ahead.fetch_max(lead, SeqCst);
                        // Uneven work, so that later items often finish first.
                        let spin = (i * 7919) % 13 * 2000;
                        let mut x = i as u64;
                        for _ in 0..spin {
                            x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                        }
                        (i * i, x)
                    };
                    let stopped = pool.install(|| {
                        in_order(items, ahead, &work, &mut |i, (square, _)| {
                            assert_eq!(square, i * i, "item {i} carries its own result");
                            seen.push(i);
                            handed_so_far.store(i + 1, std::sync::atomic::Ordering::SeqCst);
                            ControlFlow::Continue(())
                        })
                    });
                    assert!(!stopped);
                    assert_eq!(seen, (0..items).collect::<Vec<_>>(), "{threads} threads");
                    assert!(
                        claimed_ahead.into_inner() <= ahead,
                        "{threads} threads, ahead {ahead}: claimed beyond the bound"
                    );
                }
            }
        }
    }

    /// A panic in `work` (on whichever thread runs the item) or in `take` ends the pipeline
    /// and reaches the caller, on pools of every size and from outside the pool: nothing
    /// is left waiting.
    #[test]
    fn a_panic_in_work_or_take_ends_the_pipeline_and_reaches_the_caller() {
        use std::panic::{AssertUnwindSafe, catch_unwind};
        let in_pool = |threads: usize, run: &(dyn Fn() + Sync)| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            catch_unwind(AssertUnwindSafe(|| pool.install(run))).is_err()
        };
        for at in [0, 3, 9] {
            let work_panics = || {
                in_order(
                    20,
                    2,
                    &|i| {
                        assert!(i != at, "work fails at {i}");
                        i
                    },
                    &mut |_, _| ControlFlow::Continue(()),
                );
            };
            let take_panics = || {
                in_order(20, 2, &|i| i, &mut |i, _| {
                    assert!(i != at, "take fails at {i}");
                    ControlFlow::Continue(())
                });
            };
            for threads in [1, 2, 4] {
                assert!(
                    in_pool(threads, &work_panics),
                    "work at {at}, {threads} threads"
                );
                assert!(
                    in_pool(threads, &take_panics),
                    "take at {at}, {threads} threads"
                );
            }
            assert!(catch_unwind(AssertUnwindSafe(work_panics)).is_err());
            assert!(catch_unwind(AssertUnwindSafe(take_panics)).is_err());
        }
    }

    /// A `Break` from `take` ends the hand-over there, and the items after it that were not
    /// yet claimed are never worked on.
    #[test]
    fn a_break_stops_the_hand_over_and_the_claims() {
        let worked = std::sync::atomic::AtomicUsize::new(0);
        let work = |i: usize| {
            worked.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            i
        };
        let mut seen = Vec::new();
        let stopped = in_order(100, 2, &work, &mut |i, r| {
            seen.push(r);
            if i == 4 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        });
        assert!(stopped);
        assert_eq!(seen, vec![0, 1, 2, 3, 4]);
        // Items up to 4 + the bound may have been claimed, never the rest.
        assert!(worked.into_inner() <= 7);
    }
}
