//! Tuning of glibc's allocator for inference. A forward pass allocates and frees many
//! tensors of megabytes to tens of megabytes; glibc serves each from a fresh `mmap` and
//! returns it with `munmap`, so every pass faults in (and zeroes) all its memory again and
//! flushes TLBs on both cores: a profile of PointRend's head on flex showed 39 % of its time
//! in page faults. Keeping large blocks in the heap for reuse removes that (PointRend head
//! for 50 instances at 800x1067 on 2 cores: 2.42 s -> 1.73 s). Peak memory is unchanged in
//! practice: the heap holds what one pass needs and reuses it.
//!
//! Set `SEG3D_MALLOC_DEFAULTS=1` to keep glibc's defaults; other C libraries are left alone.

/// Applies the tuning once, early in `main` (before threads start allocating).
pub fn tune_for_inference() {
    if std::env::var_os("SEG3D_MALLOC_DEFAULTS").is_some() {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before the program
    // starts its worker threads.
    unsafe {
        // Serve every size from the heap instead of mmap, and return freed memory to the OS
        // only when more than 2 GiB sits unused at its top.
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

/// For a long-running server, on top of [`tune_for_inference`]: at most one malloc arena per
/// core (glibc's default is eight per core). A thread that allocates while others hold the
/// arenas gets one of its own, and with the tuning above each arena keeps the largest size it
/// reached, so a server's request threads would raise resident memory arena by arena. Measured
/// with `benches/serve.rs` on 2 cores: 88 MB after the first 8 requests and 106 MB after 1,320
/// more, still growing, with glibc's default; 80 MB and 85 MB, flat after the first 330, with
/// one arena per core, at the same speed. Call it before any thread starts.
pub fn limit_arenas_to_cores() {
    if std::env::var_os("SEG3D_MALLOC_DEFAULTS").is_some() {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        // SAFETY: mallopt only changes an allocator parameter; the caller has started no thread.
        unsafe {
            libc::mallopt(libc::M_ARENA_MAX, cores.min(i32::MAX as usize) as i32);
        }
    }
}
