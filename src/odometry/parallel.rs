//! Splitting work over threads with `std::thread::scope`: contiguous chunks, the calling thread
//! takes the first one. rayon was not measured against it: two call sites (covariances, and GICP,
//! which keeps its threads alive across iterations) did not justify a dependency, and the thread
//! count stays explicit.

/// Most threads any call uses.
pub const MAX_THREADS: usize = 16;

/// The chunk length that splits `len` items over `threads` threads.
pub fn chunk_len(len: usize, threads: usize) -> usize {
    len.div_ceil(threads.clamp(1, MAX_THREADS)).max(1)
}

/// Calls `f(start, chunk)` for contiguous chunks of `data` on up to `threads` threads; `start` is
/// the index of the chunk's first item.
pub fn for_each_chunk<T: Send, F>(data: &mut [T], threads: usize, f: F)
where
    F: Fn(usize, &mut [T]) + Sync,
{
    let len = chunk_len(data.len(), threads);
    if threads <= 1 || data.len() <= len {
        f(0, data);
        return;
    }
    std::thread::scope(|s| {
        let mut chunks = data.chunks_mut(len).enumerate();
        let first = chunks.next();
        for (i, chunk) in chunks {
            let f = &f;
            s.spawn(move || f(i * len, chunk));
        }
        if let Some((_, chunk)) = first {
            f(0, chunk);
        }
    });
}
