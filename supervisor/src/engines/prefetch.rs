//! Fetching memory into cache ahead of its use: the in-process engine decides robots in
//! place order, but their controllers sit wherever the heap put them and their
//! neighbours' broadcasts are a row of the arena apart, so each robot began with a stall.

/// Asks the CPU to fetch the first `bytes` of `item` (at most its size) into cache. A
/// hint only: it reads nothing and changes nothing but speed.
pub fn prefetch<T: ?Sized>(item: &T, bytes: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let base = (item as *const T).cast::<i8>();
        for off in (0..std::mem::size_of_val(item).min(bytes)).step_by(64) {
            // SAFETY: SSE is part of x86_64; a prefetch never faults, and the address is
            // inside `item`.
            unsafe { _mm_prefetch(base.wrapping_add(off), _MM_HINT_T0) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (item, bytes);
}
