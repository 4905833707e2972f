//! Pre-faulting the buffers a loop records into, before the loop.
//!
//! A `Vec::with_capacity(n)` reserves address space; the kernel maps each 4 KiB page only when
//! it is first written, with a page fault (and, on first touch, a zeroed page). A loop that
//! fills its recording row by row would take one such fault every few ticks, inside the loop,
//! and its resident memory would climb through the whole run, which hides a real leak in a
//! soak. [`prefault`] writes one byte-sized store per page of a vector's spare capacity before
//! the loop starts, so that every page the loop will write is already resident: the loop takes
//! no page faults on its recording, and RSS stays flat from the first tick (the `mlockall` of
//! `--rt` does the same, and locks the pages too).
//!
//! The cost is the memory itself, paid at start instead of during the run: the daemons'
//! recordings are a fixed number of bytes per tick (their JSON says how many,
//! `recording_bytes_per_tick`).

use std::mem::MaybeUninit;

/// `madvise` advice: populate the page tables readable (Linux 5.14).
const MADV_POPULATE_READ: libc::c_int = 22;
/// `madvise` advice: populate the page tables writable (Linux 5.14).
const MADV_POPULATE_WRITE: libc::c_int = 23;
/// Writable shared mappings larger than this are left alone by [`populate_mappings`] (the
/// flight record is touched by its owner; a large segment nobody writes stays unallocated).
const POPULATE_WRITE_MAX: u64 = 64 << 20;

/// What [`populate_mappings`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Populated {
    /// Mappings whose page tables were populated.
    pub mappings: usize,
    /// Their bytes.
    pub bytes: u64,
    /// Mappings the kernel refused (an old kernel, a special mapping).
    pub refused: usize,
}

/// Maps, before the loop, the pages a loop would otherwise fault in on first use: every
/// read-only or executable file mapping (code and constants of the binary and its libraries:
/// the first call of a libm branch is a page fault otherwise), the peer's shared-memory segments
/// mapped read-only, and this process's writable shared mappings up to 64 MiB (its own
/// shared-memory segments), with `madvise(MADV_POPULATE_READ / _WRITE)`; then touches
/// `stack_bytes` of the calling thread's stack. Private writable memory (heap, data) is left to
/// [`prefault`] and the buffers' owners. Never fails: a refusal is counted.
pub fn populate_mappings(stack_bytes: usize) -> Populated {
    let mut done = Populated::default();
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
    for line in maps.lines() {
        let mut f = line.split_whitespace();
        let (Some(range), Some(perms)) = (f.next(), f.next()) else {
            continue;
        };
        let path = f.nth(3).unwrap_or("");
        let Some((a, b)) = range.split_once('-') else {
            continue;
        };
        let (Ok(a), Ok(b)) = (u64::from_str_radix(a, 16), u64::from_str_radix(b, 16)) else {
            continue;
        };
        let p = perms.as_bytes();
        if p.len() < 4 || p[0] != b'r' || path.is_empty() || path.starts_with('[') {
            continue;
        }
        let writable = p[1] == b'w';
        let shared = p[3] == b's';
        let advice = match (writable, shared) {
            (false, _) => MADV_POPULATE_READ,
            (true, true) if b - a <= POPULATE_WRITE_MAX => MADV_POPULATE_WRITE,
            _ => continue,
        };
        // SAFETY: `a..b` is a whole mapping of this process as the kernel listed it; populating
        // page tables changes no contents.
        let rc = unsafe { libc::madvise(a as *mut libc::c_void, (b - a) as usize, advice) };
        if rc == 0 {
            done.mappings += 1;
            done.bytes += b - a;
        } else {
            done.refused += 1;
        }
    }
    touch_stack(stack_bytes);
    done
}

#[inline(never)]
fn touch_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    let mut buf = [0u8; CHUNK];
    for i in (0..CHUNK).step_by(PAGE_BYTES) {
        // SAFETY: `i` is inside `buf`.
        unsafe { std::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
    }
    if bytes > CHUNK {
        touch_stack(bytes - CHUNK);
    }
    std::hint::black_box(&buf);
}

/// The page size assumed for touching: the smallest the kernel uses on the supported targets.
/// Touching more often than the real page size is harmless.
const PAGE_BYTES: usize = 4096;

/// Maps every page of `v`'s spare capacity (`v.len()..v.capacity()`) now, by writing
/// `T::default()` into one element per page (a volatile write, so that it is not optimised
/// away). The length and the capacity are unchanged and nothing is allocated; the elements
/// written stay logically uninitialised (the vector's later pushes overwrite them).
pub fn prefault<T: Copy + Default>(v: &mut Vec<T>) {
    let size = std::mem::size_of::<T>().max(1);
    let stride = (PAGE_BYTES / size).max(1);
    let spare = v.spare_capacity_mut();
    let n = spare.len();
    let mut i = 0;
    while i < n {
        touch(&mut spare[i]);
        i += stride;
    }
    if n > 0 {
        touch(&mut spare[n - 1]);
    }
}

#[inline]
fn touch<T: Copy + Default>(slot: &mut MaybeUninit<T>) {
    // SAFETY: `slot` is a valid, aligned, exclusively borrowed element of the vector's buffer;
    // writing a `T` into `MaybeUninit<T>` is always allowed.
    unsafe { std::ptr::write_volatile(slot.as_mut_ptr(), T::default()) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn populating_maps_the_code_of_this_process() {
        let p = populate_mappings(64 * 1024);
        assert!(p.mappings > 0 && p.bytes > 0, "{p:?}");
    }

    /// How many of the pages spanning `bytes` bytes from `ptr` are resident (mincore(2)).
    fn resident_pages(ptr: *const u8, bytes: usize) -> usize {
        let page = PAGE_BYTES;
        let start = (ptr as usize) & !(page - 1);
        let end = (ptr as usize + bytes).div_ceil(page) * page;
        let mut vec = vec![0u8; (end - start) / page];
        // SAFETY: [start, end) is page-aligned and lies within one live allocation's pages;
        // `vec` has one byte per page.
        let r = unsafe { libc::mincore(start as *mut libc::c_void, end - start, vec.as_mut_ptr()) };
        assert_eq!(r, 0, "mincore: {}", std::io::Error::last_os_error());
        vec.iter().filter(|&&b| b & 1 == 1).count()
    }

    #[test]
    fn leaves_length_capacity_and_contents_alone() {
        let mut v: Vec<u64> = Vec::with_capacity(10_000);
        v.extend([1, 2, 3]);
        let cap = v.capacity();
        let ptr = v.as_ptr();
        prefault(&mut v);
        assert_eq!(v, [1, 2, 3]);
        assert_eq!(v.capacity(), cap);
        assert_eq!(v.as_ptr(), ptr, "no reallocation");
        // Full and empty vectors are fine too.
        let mut full = vec![7u8; 5];
        full.shrink_to_fit();
        prefault(&mut full);
        assert_eq!(full, [7; 5]);
        let mut empty: Vec<f64> = Vec::new();
        prefault(&mut empty);
        assert!(empty.is_empty());
    }

    #[test]
    fn makes_the_spare_capacity_resident() {
        // 64 MiB reserved. The allocator may hand back memory that is already resident (freed
        // by another test), so the pages inside it are first given back to the kernel
        // (MADV_DONTNEED: the contents are uninitialised anyway); then none is resident, and
        // after prefault all of them are.
        const BYTES: usize = 64 << 20;
        let mut v: Vec<u64> = Vec::with_capacity(BYTES / 8);
        let base = v.as_ptr() as usize;
        let start = base.next_multiple_of(PAGE_BYTES);
        let end = (base + BYTES) / PAGE_BYTES * PAGE_BYTES;
        let inner = (start as *const u8, end - start);
        let pages = (end - start) / PAGE_BYTES;
        // SAFETY: [start, end) is page-aligned and inside the vector's own, unused buffer.
        let r =
            unsafe { libc::madvise(start as *mut libc::c_void, end - start, libc::MADV_DONTNEED) };
        assert_eq!(r, 0, "madvise: {}", std::io::Error::last_os_error());
        let before = resident_pages(inner.0, inner.1);
        assert!(
            before < pages / 4,
            "not pre-faulted: {before} of {pages} pages resident"
        );
        prefault(&mut v);
        let after = resident_pages(inner.0, inner.1);
        assert!(
            after >= pages,
            "prefault: {after} of {pages} pages resident"
        );
        assert!(v.is_empty());
    }
}
