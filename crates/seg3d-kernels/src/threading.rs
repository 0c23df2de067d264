//! Sharing buffers with rayon's threads: raw pointers that the blocks of a conv write through,
//! each block to its own disjoint rows or pixels, and the block size that keeps every thread busy.

use std::mem::MaybeUninit;

use crate::packed::round_up;

/// A pointer that may cross threads. Every use says why its accesses do not race.
#[derive(Clone, Copy)]
pub(crate) struct SharedMut(*mut f32);

// SAFETY: the kernels write through it only to ranges that no other block touches.
unsafe impl Send for SharedMut {}
// SAFETY: as above.
unsafe impl Sync for SharedMut {}

impl SharedMut {
    pub(crate) fn new(slice: &mut [f32]) -> SharedMut {
        SharedMut(slice.as_mut_ptr())
    }

    /// Of memory not yet initialised: an output that the kernel writes in full before
    /// anything reads it, so it needs no zeroing first.
    pub(crate) fn uninit(slice: &mut [MaybeUninit<f32>]) -> SharedMut {
        SharedMut(slice.as_mut_ptr().cast())
    }

    /// The pointer (a method, so that closures capture the wrapper, not the raw field).
    pub(crate) fn get(self) -> *mut f32 {
        self.0
    }
}

/// A new buffer of `len` values that `write` fills, allocated without zeroing (a kernel's output,
/// tens of megabytes, written in full by the kernel): `write` gets the `len` uninitialised
/// values (a conv passes them on as [`SharedMut::uninit`]).
///
/// # Safety
/// When `write` returns `Ok`, it has written every one of the `len` values.
pub(crate) unsafe fn filled_vec<E>(
    len: usize,
    write: impl FnOnce(&mut [MaybeUninit<f32>]) -> Result<(), E>,
) -> Result<Vec<f32>, E> {
    let mut out = Vec::with_capacity(len);
    write(&mut out.spare_capacity_mut()[..len])?;
    // SAFETY: the caller guarantees that `write`, having returned `Ok`, wrote all `len` values.
    unsafe { out.set_len(len) };
    Ok(out)
}

/// A read-only pointer that may cross threads.
#[derive(Clone, Copy)]
pub(crate) struct Shared(*const f32);

// SAFETY: only read, while the slice it came from is borrowed for the whole parallel loop.
unsafe impl Send for Shared {}
// SAFETY: as above.
unsafe impl Sync for Shared {}

impl Shared {
    pub(crate) fn new(slice: &[f32]) -> Shared {
        Shared(slice.as_ptr())
    }

    /// The pointer (a method, so that closures capture the wrapper, not the raw field).
    pub(crate) fn get(self) -> *const f32 {
        self.0
    }
}

/// Items per block for `total` items: at most `target` (rounded up to a multiple of
/// `multiple`), but small enough for four blocks per thread when there is enough work, so
/// that uneven blocks and other load on the cores even out.
pub(crate) fn block_size(total: usize, target: usize, multiple: usize) -> usize {
    let per_block = total.div_ceil(4 * rayon::current_num_threads()).max(1);
    round_up(per_block.min(target), multiple)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_are_multiples_within_the_target() {
        for total in [1, 7, 70, 950, 60800] {
            let b = block_size(total, 96, 6);
            assert_eq!(b % 6, 0);
            assert!(b <= 96, "{total}: {b}");
            assert!(b >= 6);
        }
    }
}
