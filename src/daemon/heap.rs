//! The process's heap, as the C allocator sees it: what is in use and what it holds free.
//!
//! A daemon that runs for weeks must not grow. RSS alone cannot tell a leak (bytes in use grow) from
//! an allocator that keeps freed memory in its per-thread arenas (bytes in use flat, free bytes
//! held grow); glibc's `mallinfo2` tells them apart. It exists only with glibc; elsewhere [`stats`]
//! is `None`.

use serde::Serialize;

/// The allocator's counters, in bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct HeapStats {
    /// Allocated and not yet freed (arena chunks plus chunks mapped on their own).
    pub in_use: u64,
    /// Freed, but held by the allocator's arenas rather than returned to the system.
    pub free_held: u64,
}

/// The allocator's counters now (it takes each arena's lock for a moment: call it seldom).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
pub fn stats() -> Option<HeapStats> {
    // SAFETY: mallinfo2 takes no arguments and returns a plain struct by value (glibc ≥ 2.33).
    let m = unsafe { nix::libc::mallinfo2() };
    Some(HeapStats { in_use: (m.uordblks + m.hblkhd) as u64, free_held: m.fordblks as u64 })
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn stats() -> Option<HeapStats> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[test]
    fn a_held_allocation_shows_in_use_and_its_release_does_not() {
        // other tests allocate beside this one: only what 64 MiB held and freed must show
        let block: Vec<u8> = vec![1; 64 << 20];
        let during = stats().unwrap();
        assert!(during.in_use >= 64 << 20, "{during:?}");
        drop(std::hint::black_box(block));
        let after = stats().unwrap();
        assert!(after.in_use < during.in_use, "{during:?} → {after:?}");
    }
}
