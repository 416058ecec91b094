//! Signals: the requests to stop that a training run heeds (Ctrl-C, SIGTERM, and the SIGUSR1
//! that Slurm sends before a job's time limit), and asking another process to stop (what
//! `flapai experiment seeds` does to its training runs when it is itself stopped: each run then
//! checkpoints and exits, as on Ctrl-C), and the time this process spent stopped (SIGSTOP,
//! Ctrl-Z), which its time tables leave out.

#[cfg(not(target_arch = "wasm32"))]
use std::sync::Once;
use std::sync::atomic::AtomicBool;
#[cfg(not(target_arch = "wasm32"))]
use std::sync::atomic::{AtomicU32, Ordering};

/// Set by the first Ctrl-C / SIGTERM: finish the episode, checkpoint, exit.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// Installs the Ctrl-C handler once per process. A second Ctrl-C exits at once (the last
/// checkpoint on disk stays good: checkpoints are replaced atomically). Nothing in a browser.
pub fn install_stop_handler() {
    #[cfg(not(target_arch = "wasm32"))]
    {
        static ONCE: Once = Once::new();
        static HITS: AtomicU32 = AtomicU32::new(0);
        ONCE.call_once(|| {
            let _ = ctrlc::set_handler(|| {
                if HITS.fetch_add(1, Ordering::SeqCst) > 0 {
                    std::process::exit(130);
                }
                STOP.store(true, Ordering::SeqCst);
            });
        });
    }
}

/// Set by SIGUSR1, the signal a Slurm job asks for some minutes before its time limit
/// (`sbatch --signal=B:USR1@SECONDS`): stop as on Ctrl-C, and the task then asks to be
/// requeued.
pub static TIME_UP: AtomicBool = AtomicBool::new(false);

/// Makes SIGUSR1 stop the training loop as Ctrl-C does, and set [`TIME_UP`] (once per process;
/// nothing where there are no signals).
pub fn install_time_limit_handler() {
    #[cfg(unix)]
    {
        static ONCE: Once = Once::new();
        extern "C" fn on_usr1(_: libc::c_int) {
            // Only atomic stores: async-signal-safe.
            TIME_UP.store(true, Ordering::SeqCst);
            STOP.store(true, Ordering::SeqCst);
        }
        ONCE.call_once(|| {
            let handler = on_usr1 as extern "C" fn(libc::c_int);
            // SAFETY: the handler only stores to atomics, which is async-signal-safe, and it
            // lives for the whole program; `signal` with a valid signal number has no other
            // precondition.
            unsafe {
                libc::signal(libc::SIGUSR1, handler as libc::sighandler_t);
            }
        });
    }
}

/// Sends SIGTERM to process `pid`; false if it is gone (or this platform has no signals).
pub fn terminate(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: `kill` only sends a signal; any pid and signal number are valid arguments.
        unsafe { libc::kill(pid, libc::SIGTERM) == 0 }
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        false
    }
}

/// Whether process `pid` exists on this host (one of another user's counts).
pub fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // SAFETY: signal 0 sends nothing; `kill` only checks that the pid exists.
        let alive = unsafe { libc::kill(pid, 0) } == 0;
        alive || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// Nanoseconds this process has spent stopped (by SIGSTOP, or Ctrl-Z's SIGTSTP) and then
/// continued, since [`watch_pauses`] began watching: 0 where there are no signals.
pub fn stopped_nanos() -> u64 {
    #[cfg(unix)]
    {
        pauses::STOPPED.load(Ordering::Relaxed)
    }
    #[cfg(not(unix))]
    {
        0
    }
}

/// Starts watching for pauses, once per process: a thread notes the time every
/// [`pauses::TICK`], and the SIGCONT that ends a stop adds the time since its last note to
/// [`stopped_nanos`]. A stopped process cannot see its own stop begin (SIGSTOP cannot be
/// caught); the thread's last note before it is at most a tick old.
pub fn watch_pauses() {
    #[cfg(unix)]
    {
        static ONCE: Once = Once::new();
        ONCE.call_once(|| {
            pauses::LAST_TICK.store(pauses::now(), Ordering::Relaxed);
            let handler = pauses::on_cont as extern "C" fn(libc::c_int);
            // SAFETY: the handler reads the monotonic clock (`clock_gettime` is
            // async-signal-safe) and touches only atomics; it lives for the whole program.
            unsafe {
                libc::signal(libc::SIGCONT, handler as libc::sighandler_t);
            }
            let spawned = std::thread::Builder::new()
                .name("flapai-pauses".into())
                .spawn(|| {
                    loop {
                        pauses::tick();
                        std::thread::sleep(pauses::TICK);
                    }
                });
            // Without the thread a stop is counted from the watch's start: leave pauses
            // uncounted instead.
            if spawned.is_err() {
                // SAFETY: restoring the default action of SIGCONT (continue) is always valid.
                unsafe {
                    libc::signal(libc::SIGCONT, libc::SIG_DFL);
                }
            }
        });
    }
}

#[cfg(unix)]
mod pauses {
    use std::sync::atomic::{AtomicU64, Ordering};
    use std::time::Duration;

    /// How often the watch notes the time: a stop is counted from the last note before it.
    pub(super) const TICK: Duration = Duration::from_millis(20);

    /// Nanoseconds stopped so far.
    pub(super) static STOPPED: AtomicU64 = AtomicU64::new(0);

    /// The monotonic clock at the watch's last note.
    pub(super) static LAST_TICK: AtomicU64 = AtomicU64::new(0);

    /// The gap the watch found before its last note, where it was longer than normal (else 0):
    /// after a stop the watch's thread may wake and note the time before the SIGCONT handler
    /// runs, and then the handler finds the gap here instead of in [`LAST_TICK`].
    static LONG_GAP: AtomicU64 = AtomicU64::new(0);

    /// A gap between notes longer than this was a stop (or, without a SIGCONT, a late thread).
    fn normal() -> u64 {
        2 * TICK.as_nanos() as u64
    }

    /// The watch's note: the gap since the last one is kept in [`LONG_GAP`] before the time is
    /// noted, so that a handler running at any point in between finds the gap in one or the
    /// other.
    pub(super) fn tick() {
        let now = now();
        let gap = now.saturating_sub(LAST_TICK.load(Ordering::Relaxed));
        LONG_GAP.store(if gap > normal() { gap } else { 0 }, Ordering::Relaxed);
        LAST_TICK.store(now, Ordering::Relaxed);
    }

    /// The monotonic clock in nanoseconds (async-signal-safe).
    pub(super) fn now() -> u64 {
        let mut t = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: `t` is a valid timespec to write; CLOCK_MONOTONIC always exists on Linux and
        // the BSDs.
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t);
        }
        (t.tv_sec as u64) * 1_000_000_000 + t.tv_nsec as u64
    }

    /// SIGCONT: the time since the watch's last note (or the long gap the watch found just
    /// before it, if its thread woke first), beyond a tick and a margin for a late note, was
    /// spent stopped.
    pub(super) extern "C" fn on_cont(_: libc::c_int) {
        let now = now();
        let since_note = now.saturating_sub(LAST_TICK.swap(now, Ordering::Relaxed));
        let gap = since_note.max(LONG_GAP.swap(0, Ordering::Relaxed));
        if gap > normal() {
            STOPPED.fetch_add(gap - normal(), Ordering::Relaxed);
        }
    }
}
