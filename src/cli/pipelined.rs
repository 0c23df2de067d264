//! A set of items run in two stages, the front of the next item overlapping the back of this
//! one: `run --sequence` reads and detects frame k+1 on a second thread while this thread lifts
//! and writes frame k. The backs run on the calling thread in item order, so what they print
//! and write comes out as a run one item after the other would make it.
//!
//! At most two items are in flight: the front hands its value over through a channel that
//! holds none (a rendezvous), so it starts item k+2 only once the back has taken k+1, that is
//! once the back of k is done. A panic in either stage ends the other (the front finds no one
//! to hand to, the back finds the front gone) and is resumed on the calling thread: it never
//! hangs.

use std::sync::mpsc;
use std::thread;

/// Whether the fronts run ahead of the backs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overlap {
    /// The front of item k+1 runs on a second thread during the back of item k.
    Pipelined,
    /// Front then back, item after item, on the calling thread.
    Sequential,
}

/// Runs `front(i)` then `back(i, its value)` for each item `i` of `0..n`, the backs in order
/// on this thread, the fronts with `overlap`. Stops at the first error of `back` and returns
/// it (the front of the next item may have run, its value is dropped). A panic of either
/// stage is resumed here once both have stopped.
pub fn run<A: Send, E>(
    n: usize,
    overlap: Overlap,
    front: impl Fn(usize) -> A + Sync,
    mut back: impl FnMut(usize, A) -> Result<(), E>,
) -> Result<(), E> {
    if overlap == Overlap::Sequential || n < 2 {
        return (0..n).try_for_each(|i| back(i, front(i)));
    }
    let front = &front;
    thread::scope(|scope| {
        let (hand, take) = mpsc::sync_channel::<A>(0);
        let ahead = thread::Builder::new().name("seg3d-front".into()).spawn_scoped(scope, move || {
            for i in 0..n {
                // The back has stopped (an error or a panic): nothing more is wanted.
                if hand.send(front(i)).is_err() {
                    break;
                }
            }
        });
        let Ok(ahead) = ahead else {
            // No second thread to be had: the same work, in turn.
            return (0..n).try_for_each(|i| back(i, front(i)));
        };
        let mut outcome = Ok(());
        for i in 0..n {
            // An Err: the front panicked, resumed below.
            let Ok(value) = take.recv() else { break };
            if let Err(e) = back(i, value) {
                outcome = Err(e);
                break;
            }
        }
        drop(take);
        if let Err(panic) = ahead.join() {
            std::panic::resume_unwind(panic);
        }
        outcome
    })
}

#[cfg(test)]
mod tests {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    use super::*;

    /// Every item's front and back, in both modes: the backs in order, each with its front's
    /// value, and all of the items.
    #[test]
    fn backs_run_in_order_with_their_fronts_values() {
        for overlap in [Overlap::Pipelined, Overlap::Sequential] {
            for n in [0, 1, 2, 7] {
                let mut seen = Vec::new();
                let r: Result<(), ()> = run(
                    n,
                    overlap,
                    |i| i * 10,
                    |i, v| {
                        seen.push((i, v));
                        Ok(())
                    },
                );
                assert_eq!(r, Ok(()));
                assert_eq!(seen, (0..n).map(|i| (i, i * 10)).collect::<Vec<_>>(), "{overlap:?}, {n} items");
            }
        }
    }

    /// Pipelined, the front of item 1 runs while the back of item 0 does: the back of 0 waits
    /// for it (a run in turn would wait forever, here for a minute and then fail).
    #[test]
    fn the_next_front_runs_during_a_back() {
        let (started, wait) = mpsc::channel();
        let started = Mutex::new(started);
        let r: Result<(), ()> = run(
            3,
            Overlap::Pipelined,
            |i| started.lock().unwrap().send(i).unwrap(),
            |i, ()| {
                if i == 0 {
                    assert_eq!(wait.recv_timeout(Duration::from_secs(60)), Ok(0));
                    assert_eq!(wait.recv_timeout(Duration::from_secs(60)), Ok(1), "front 1 during back 0");
                }
                Ok(())
            },
        );
        assert_eq!(r, Ok(()));
    }

    /// At most two items in flight: while the back of item k runs, no front past k+1 has
    /// started.
    #[test]
    fn no_front_runs_two_items_ahead() {
        let furthest = AtomicUsize::new(0);
        let r: Result<(), ()> = run(
            20,
            Overlap::Pipelined,
            |i| furthest.fetch_max(i, Ordering::SeqCst),
            |i, _| {
                std::thread::yield_now();
                assert!(furthest.load(Ordering::SeqCst) <= i + 1, "item {i}");
                Ok(())
            },
        );
        assert_eq!(r, Ok(()));
    }

    /// An error of a back stops the run there: no later back runs, and the error is returned.
    #[test]
    fn a_back_error_stops_the_run() {
        for overlap in [Overlap::Pipelined, Overlap::Sequential] {
            let mut backs = Vec::new();
            let r = run(
                10,
                overlap,
                |i| i,
                |i, _| {
                    backs.push(i);
                    if i == 3 { Err(format!("item {i}")) } else { Ok(()) }
                },
            );
            assert_eq!(r, Err("item 3".to_string()), "{overlap:?}");
            assert_eq!(backs, [0, 1, 2, 3], "{overlap:?}");
        }
    }

    /// The message of a panic's payload.
    fn message(payload: Box<dyn std::any::Any + Send>) -> String {
        match payload.downcast::<&str>() {
            Ok(s) => s.to_string(),
            Err(payload) => *payload.downcast::<String>().expect("a panic message"),
        }
    }

    /// A panic in the front, or in the back, ends the run with that panic (not a hang), after
    /// the backs before it.
    #[test]
    fn a_panic_in_either_stage_is_resumed_not_hung() {
        let backs = AtomicUsize::new(0);
        let panicked = std::panic::catch_unwind(|| {
            let _: Result<(), ()> = run(
                10,
                Overlap::Pipelined,
                |i| assert!(i != 4, "front 4"),
                |_, ()| {
                    backs.fetch_add(1, Ordering::SeqCst);
                    Ok(())
                },
            );
        });
        assert_eq!(message(panicked.expect_err("the front's panic")), "front 4");
        assert_eq!(backs.load(Ordering::SeqCst), 4, "the backs of items 0 to 3");

        let panicked = std::panic::catch_unwind(|| {
            let _: Result<(), ()> = run(
                10,
                Overlap::Pipelined,
                |i| i,
                |i, _| {
                    assert!(i != 2, "back 2");
                    Ok(())
                },
            );
        });
        assert_eq!(message(panicked.expect_err("the back's panic")), "back 2");
    }
}
