//! Asking another process to stop: what `flapai experiment seeds` does to its training runs when
//! it is itself stopped (each run then checkpoints and exits, as on Ctrl-C).

/// Sends SIGTERM to process `pid`; false if it is gone (or this platform has no signals).
pub fn terminate(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else {
            return false;
        };
        // Safety: `kill` only sends a signal; any pid and signal number are valid arguments.
        unsafe { libc::kill(pid, libc::SIGTERM) == 0 }
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        false
    }
}
