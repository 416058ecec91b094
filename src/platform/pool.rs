//! A tiny fork-join pool for stepping envs in lock step: persistent workers that spin briefly
//! between jobs, and a fixed part per worker.
//!
//! Why not rayon: a batch step is a few tens of microseconds, and on the 2-core VMs this project
//! runs on, waking a sleeping thread costs about as much (`docs/speed.md`), so rayon's
//! fork-join made a 2-thread batch *slower* than one thread. Here the workers spin for a short
//! while after each job, so back-to-back steps find them awake, and worker `w` always gets part
//! `w`, so each env's state stays in one core's cache. After the spin window they park, and
//! an idle pool costs nothing.

use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

/// How long an idle worker spins before it parks.
const SPIN: Duration = Duration::from_micros(500);

type Job = dyn Fn(usize) + Sync;

struct Shared {
    /// Bumped once per job; workers wait for it to change.
    epoch: AtomicU64,
    /// Workers that have not finished the current job.
    pending: AtomicUsize,
    quit: AtomicBool,
    panicked: AtomicBool,
    /// The current job. Written only by `run` while no job is in flight.
    job: UnsafeCell<Option<*const Job>>,
    parked: Vec<AtomicBool>,
}

// SAFETY: `job` is written only by `run` before it publishes the epoch (Release) and while no
// worker is reading it (all finished the previous job: `pending` is 0, Acquire); workers read it
// only after seeing the new epoch (Acquire). The pointee outlives every use: `run` does not
// return until every worker has finished with it.
unsafe impl Sync for Shared {}
// SAFETY: the raw job pointer is the only field that is not `Send`, and the reasons above for
// sharing it hold for moving `Shared` (inside its `Arc`) to the workers.
unsafe impl Send for Shared {}

/// Persistent workers that run `f(part)` for parts 1..n while the caller runs part 0.
pub struct SpinPool {
    shared: Arc<Shared>,
    threads: Vec<Thread>,
    handles: Vec<JoinHandle<()>>,
}

impl SpinPool {
    /// A pool with `parts - 1` worker threads (the caller is part 0).
    pub fn new(parts: usize) -> SpinPool {
        let workers = parts.saturating_sub(1);
        let shared = Arc::new(Shared {
            epoch: AtomicU64::new(0),
            pending: AtomicUsize::new(0),
            quit: AtomicBool::new(false),
            panicked: AtomicBool::new(false),
            job: UnsafeCell::new(None),
            parked: (0..workers).map(|_| AtomicBool::new(false)).collect(),
        });
        let handles: Vec<JoinHandle<()>> = (0..workers)
            .map(|w| {
                let shared = Arc::clone(&shared);
                thread::Builder::new()
                    .name(format!("flapai-env-{}", w + 1))
                    .spawn(move || worker(&shared, w))
                    .expect("cannot start an env worker thread")
            })
            .collect();
        let threads = handles.iter().map(|h| h.thread().clone()).collect();
        SpinPool {
            shared,
            threads,
            handles,
        }
    }

    /// Number of parts a job is split into.
    pub fn parts(&self) -> usize {
        self.handles.len() + 1
    }

    /// Runs `f(0)` here and `f(1)`, ..., `f(parts - 1)` on the workers; returns when all are done.
    pub fn run(&self, f: &(dyn Fn(usize) + Sync)) {
        let s = &*self.shared;
        if self.handles.is_empty() {
            f(0);
            return;
        }
        // SAFETY: see `Shared`; the lifetime is erased only for the duration of this call.
        let ptr: *const Job =
            unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), &'static Job>(f) };
        // SAFETY: see `Shared`: workers read the job only after the epoch below is bumped.
        unsafe { *s.job.get() = Some(ptr) };
        s.pending.store(self.handles.len(), Ordering::Relaxed);
        s.epoch.fetch_add(1, Ordering::SeqCst);
        for (w, t) in self.threads.iter().enumerate() {
            if s.parked[w].load(Ordering::SeqCst) {
                t.unpark();
            }
        }
        // Wait for the workers even if part 0 panics: they hold a pointer to `f`.
        let mine = catch_unwind(AssertUnwindSafe(|| f(0)));
        let mut spins = 0u32;
        while s.pending.load(Ordering::Acquire) != 0 {
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(1024) {
                thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        if let Err(p) = mine {
            std::panic::resume_unwind(p);
        }
        if s.panicked.swap(false, Ordering::SeqCst) {
            panic!("an env worker thread panicked");
        }
    }
}

fn worker(s: &Shared, w: usize) {
    let mut seen = 0u64;
    loop {
        // Wait for a new job: spin, then park.
        let start = Instant::now();
        let mut spins = 0u32;
        let epoch = loop {
            let e = s.epoch.load(Ordering::Acquire);
            if e != seen {
                break e;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(256) && start.elapsed() > SPIN {
                s.parked[w].store(true, Ordering::SeqCst);
                if s.epoch.load(Ordering::SeqCst) == seen {
                    thread::park();
                }
                s.parked[w].store(false, Ordering::SeqCst);
            } else {
                std::hint::spin_loop();
            }
        };
        seen = epoch;
        if s.quit.load(Ordering::Acquire) {
            return;
        }
        // SAFETY: see `Shared`.
        let job = unsafe { (*s.job.get()).expect("a published job") };
        // SAFETY: the job outlives this call: `run` waits for every worker before it returns.
        let part = || unsafe { (*job)(w + 1) };
        if catch_unwind(AssertUnwindSafe(part)).is_err() {
            s.panicked.store(true, Ordering::SeqCst);
        }
        s.pending.fetch_sub(1, Ordering::Release);
    }
}

impl Drop for SpinPool {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        self.shared.epoch.fetch_add(1, Ordering::SeqCst);
        for t in &self.threads {
            t.unpark();
        }
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_part_runs_once_per_job() {
        let pool = SpinPool::new(3);
        let hits: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        for round in 1..=200 {
            pool.run(&|p| {
                hits[p].fetch_add(1, Ordering::SeqCst);
            });
            assert!(hits.iter().all(|h| h.load(Ordering::SeqCst) == round));
            if round % 50 == 0 {
                thread::sleep(Duration::from_millis(2)); // let the workers park
            }
        }
    }

    #[test]
    fn a_panicking_part_is_reported() {
        let pool = SpinPool::new(2);
        let r = catch_unwind(AssertUnwindSafe(|| {
            pool.run(&|p| assert!(p != 1, "part 1"))
        }));
        assert!(r.is_err());
        pool.run(&|_| {}); // still usable
    }
}
