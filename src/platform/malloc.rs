//! glibc's allocator, told to keep freed memory for reuse.
//!
//! A CNN train step allocates and frees tensors of a few MB each (the first convolution's output
//! is 2.9 MB at batch 32). glibc serves those with `mmap` and returns them with `munmap`, or
//! trims its heaps with `madvise`, and each return flushes the TLB of every core the process
//! runs on (an inter-processor interrupt). Profiled, that was a third of a CNN train step
//! (`docs/speed.md` has the measurement). Memory freed stays with the process, bounded by its
//! peak use; blocks above 64 MB (the replay memory) still map and unmap.

#[cfg(all(target_os = "linux", target_env = "gnu"))]
/// Allocations from this size up are mapped on their own.
const MMAP_THRESHOLD: i32 = 64 << 20;
#[cfg(all(target_os = "linux", target_env = "gnu"))]
/// Free memory at the top of a heap is returned to the system above this size.
const TRIM_THRESHOLD: i32 = 512 << 20;

/// Sets glibc's thresholds (elsewhere, nothing). Call once, first thing in `main`.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes the allocator's parameters; any value is valid for it.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
    }
}
