//! Memory hints: software prefetch and transparent huge pages.

/// Asks the kernel to back the 2 MiB-aligned part of `addr .. addr + len` with
/// transparent huge pages (Linux `madvise(MADV_HUGEPAGE)`; call it before the first
/// touch). A hint: elsewhere, or when the kernel declines (THP `never`), nothing
/// changes. Large arrays written once or read at random (graph arrays, batch
/// coefficient matrices) then take a page fault per 2 MiB instead of per 4 KiB
/// and miss the TLB less.
///
/// The range must lie inside one live allocation of the caller's.
pub fn advise_huge_pages(addr: usize, len: usize) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let (lo, hi) = (addr.next_multiple_of(HUGE), (addr + len) / HUGE * HUGE);
        if hi > lo {
            // SAFETY: the range lies inside an allocation of the caller's (the
            // contract above); the advice only changes how untouched pages are
            // backed, never their contents. A failure (kernel without THP) is
            // harmless and ignored.
            unsafe {
                libc::madvise(lo as *mut libc::c_void, hi - lo, libc::MADV_HUGEPAGE);
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = (addr, len);
}

/// How far into the cache hierarchy a [`prefetch`] brings a line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prefetch {
    /// Into L1 (and the outer levels): needed within some hundred cycles.
    L1,
    /// Into L2 (not L1): needed within some microseconds, L1 too busy to hold it.
    L2,
    /// Non-temporal: read once, kept out of the outer caches where it can be.
    Stream,
}

/// A software prefetch of the cache line holding `x`: a hint (it never faults,
/// changes no value and reads nothing observable). `x86_64` only (SSE, part of
/// the baseline); elsewhere it does nothing, and the hardware prefetchers alone
/// stream the data.
#[inline(always)]
pub fn prefetch<T>(x: &T, level: Prefetch) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch instruction takes any address, never faults and has no
    // architectural effect; SSE is part of the x86-64 baseline.
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_NTA, _MM_HINT_T0, _MM_HINT_T1};
        let p = (x as *const T).cast::<i8>();
        match level {
            Prefetch::L1 => _mm_prefetch::<_MM_HINT_T0>(p),
            Prefetch::L2 => _mm_prefetch::<_MM_HINT_T1>(p),
            Prefetch::Stream => _mm_prefetch::<_MM_HINT_NTA>(p),
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (x, level);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hints change no value, at any alignment, on any length (empty included).
    #[test]
    fn hints_leave_values_alone() {
        let mut v: Vec<u64> = (0..(3 << 20) / 8).collect();
        advise_huge_pages(v.as_ptr() as usize, v.len() * 8);
        advise_huge_pages(v.as_ptr() as usize + 3, 5);
        advise_huge_pages(v.as_ptr() as usize, 0);
        for (i, x) in v.iter().enumerate().step_by(4097) {
            for l in [Prefetch::L1, Prefetch::L2, Prefetch::Stream] {
                prefetch(x, l);
            }
            assert_eq!(*x, i as u64);
        }
        v[0] = 7;
        assert_eq!(v[0], 7);
    }
}
