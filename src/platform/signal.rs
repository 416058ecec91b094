//! Signals: the requests to stop that a training run heeds (Ctrl-C, SIGTERM, and the SIGUSR1
//! that Slurm sends before a job's time limit), and asking another process to stop (what
//! `flapai experiment seeds` does to its training runs when it is itself stopped: each run then
//! checkpoints and exits, as on Ctrl-C).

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
