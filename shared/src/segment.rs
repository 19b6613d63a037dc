//! A run's small shared-memory segment of atomics (`/dev/shm/<name>`): made by its holder
//! (it must not exist yet), opened by the others, and told apart from another run's by
//! its size, a magic word and the fleet size in its header. The doorbell and the lives
//! are two.

use rustix::fs::Mode;
use rustix::mm::{mmap, munmap, MapFlags, ProtFlags};
use rustix::shm;
use rustix::thread::futex;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// Why a segment could not be made or opened.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    /// A system call failed.
    #[error("{kind} {name}: {what}: {err}")]
    Os {
        /// Which segment (`doorbell`, `lives`).
        kind: &'static str,
        /// The segment's name.
        name: String,
        /// The call.
        what: &'static str,
        /// The error.
        err: rustix::io::Errno,
    },
    /// The segment is not one of a run of this size.
    #[error("{kind} {name}: {why}")]
    Invalid {
        /// Which segment (`doorbell`, `lives`).
        kind: &'static str,
        /// The segment's name.
        name: String,
        /// What is wrong.
        why: String,
    },
}

/// What a segment is: its kind (for errors), name, size and header.
pub(crate) struct Shape<'a> {
    pub kind: &'static str,
    pub name: &'a str,
    pub len: usize,
    /// Offset of the header: the magic word, then the fleet size.
    pub header: usize,
    pub magic: u32,
    pub robots: u32,
}

impl Shape<'_> {
    pub(crate) fn invalid(&self, why: String) -> SegmentError {
        SegmentError::Invalid {
            kind: self.kind,
            name: self.name.to_string(),
            why,
        }
    }

    fn os(&self, what: &'static str) -> impl FnOnce(rustix::io::Errno) -> SegmentError + '_ {
        move |err| SegmentError::Os {
            kind: self.kind,
            name: self.name.to_string(),
            what,
            err,
        }
    }
}

/// One mapping of a segment.
pub(crate) struct Segment {
    base: NonNull<u8>,
    len: usize,
}

// Only atomics are accessed through the mapping.
unsafe impl Send for Segment {}
unsafe impl Sync for Segment {}

impl Segment {
    /// Makes the segment, writable; `fill` writes its own words before the magic word
    /// (written last, with release) says it is ready.
    pub(crate) fn create(s: &Shape, fill: impl FnOnce(&Segment)) -> Result<Self, SegmentError> {
        let fd = shm::open(
            s.name,
            shm::OFlags::CREATE | shm::OFlags::EXCL | shm::OFlags::RDWR,
            Mode::RUSR | Mode::WUSR,
        )
        .map_err(s.os("shm_open"))?;
        rustix::fs::ftruncate(&fd, s.len as u64).map_err(s.os("ftruncate"))?;
        let seg = Self::map(&fd, s.len, true).map_err(s.os("mmap"))?;
        seg.word(s.header + 4).store(s.robots, Ordering::Relaxed);
        fill(&seg);
        seg.word(s.header).store(s.magic, Ordering::Release);
        Ok(seg)
    }

    /// Opens the segment a holder made, checking its size, magic word and fleet size.
    pub(crate) fn open(s: &Shape, writable: bool) -> Result<Self, SegmentError> {
        let flags = if writable {
            shm::OFlags::RDWR
        } else {
            shm::OFlags::RDONLY
        };
        let fd = shm::open(s.name, flags, Mode::empty()).map_err(s.os("shm_open"))?;
        let size = rustix::fs::fstat(&fd).map_err(s.os("fstat"))?.st_size;
        if size != s.len as i64 {
            return Err(s.invalid(format!(
                "{size} bytes, a run of {} robots needs {}",
                s.robots, s.len
            )));
        }
        let seg = Self::map(&fd, s.len, writable).map_err(s.os("mmap"))?;
        let (magic, n) = (
            seg.word(s.header).load(Ordering::Acquire),
            seg.word(s.header + 4).load(Ordering::Relaxed),
        );
        if magic != s.magic || n != s.robots {
            return Err(s.invalid(format!(
                "not ready or not this run's (magic {magic:#x}, robots {n})"
            )));
        }
        Ok(seg)
    }

    fn map(fd: &rustix::fd::OwnedFd, len: usize, writable: bool) -> rustix::io::Result<Self> {
        let prot = if writable {
            ProtFlags::READ | ProtFlags::WRITE
        } else {
            ProtFlags::READ
        };
        // SAFETY: a fresh shared mapping of the whole segment; unmapped in Drop only.
        let p = unsafe { mmap(std::ptr::null_mut(), len, prot, MapFlags::SHARED, fd, 0)? };
        Ok(Self {
            base: NonNull::new(p.cast()).ok_or(rustix::io::Errno::NOMEM)?,
            len,
        })
    }

    /// The segment's size in bytes.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The 32-bit word at `offset` (a multiple of 4, inside the segment).
    pub(crate) fn word(&self, offset: usize) -> &AtomicU32 {
        debug_assert!(offset.is_multiple_of(4) && offset + 4 <= self.len);
        // SAFETY: in bounds and aligned (page-aligned base); any bit pattern is a valid u32.
        unsafe { &*self.base.as_ptr().add(offset).cast::<AtomicU32>() }
    }

    /// The start of the mapping, for a caller's wider atomics (aligned by its layout).
    pub(crate) fn base(&self) -> NonNull<u8> {
        self.base
    }
}

/// Waits until the word `w` of a segment moves from `seen`, at most `timeout`.
pub(crate) fn wait(w: &AtomicU32, seen: u32, timeout: Duration) {
    let ts = rustix::time::Timespec {
        tv_sec: timeout.as_secs() as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    // A moved word (EAGAIN), a timeout, a signal: the caller looks again either way.
    let _ = futex::wait(w, futex::Flags::empty(), seen, Some(&ts));
}

impl Drop for Segment {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        let _ = unsafe { munmap(self.base.as_ptr().cast(), self.len) };
    }
}

/// Tests: unlinks the segment of this name when dropped.
#[cfg(test)]
pub(crate) struct Unlink(pub String);

#[cfg(test)]
impl Drop for Unlink {
    fn drop(&mut self) {
        let _ = shm::unlink(self.0.as_str());
    }
}
