//! The lives of a run's robots: which generation of its services each robot opens.
//!
//! A robot's services are named by its life (`frame/<id>/<life>`, `action/<id>/<life>`,
//! see [`crate::ipc`]). When the medium declares a robot dead it drops that life's
//! services and makes the next life's, so nothing the dead process held — nor anything
//! another process took after it — reaches the robot that replaces it. A life is also
//! given up when a process that is not a robot of the run holds one of its ports before
//! the robot said hello (the medium sees it and moves on).
//!
//! This segment says each robot's current life: one word per robot in
//! `/dev/shm/<prefix>lives`, written only by the process that holds the robots' services
//! (the medium, or a host agent for its robots); robots map it read-only, read their word
//! before opening their ports and wait on it when a life is refused them. A word moves
//! only forward.

use rustix::fd::OwnedFd;
use rustix::fs::Mode;
use rustix::mm::{mmap, munmap, MapFlags, ProtFlags};
use rustix::shm;
use rustix::thread::futex;
use std::ptr::NonNull;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

const MAGIC: u32 = 0x5357_4c56; // "SWLV"
const WORDS: usize = 64;

/// Why the lives segment could not be made or opened.
#[derive(Debug, thiserror::Error)]
pub enum LivesError {
    /// A system call failed.
    #[error("lives {name}: {what}: {err}")]
    Os {
        /// The segment.
        name: String,
        /// The call.
        what: &'static str,
        /// The error.
        err: rustix::io::Errno,
    },
    /// The segment is not one of a run of this size.
    #[error("lives {name}: {why}")]
    Invalid {
        /// The segment.
        name: String,
        /// What is wrong.
        why: String,
    },
}

/// The shared-memory name of the lives of the run with `prefix`.
pub fn name(prefix: &str) -> String {
    format!("/{prefix}lives")
}

fn len(robots: u32) -> usize {
    WORDS + 4 * robots as usize
}

/// One run's lives, mapped: writable by their holder, read-only for robots.
pub struct Lives {
    base: NonNull<u8>,
    len: usize,
    robots: u32,
    writable: bool,
}

// Only atomics are accessed through the mapping.
unsafe impl Send for Lives {}
unsafe impl Sync for Lives {}

impl std::fmt::Debug for Lives {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Lives")
            .field("robots", &self.robots)
            .field("writable", &self.writable)
            .finish()
    }
}

impl Lives {
    /// Creates the lives of a run of `robots`, every robot in life 0 (it must not exist).
    pub fn create(prefix: &str, robots: u32) -> Result<Self, LivesError> {
        let name = name(prefix);
        let os = |what, err| LivesError::Os {
            name: name.clone(),
            what,
            err,
        };
        let fd = shm::open(
            name.as_str(),
            shm::OFlags::CREATE | shm::OFlags::EXCL | shm::OFlags::RDWR,
            Mode::RUSR | Mode::WUSR,
        )
        .map_err(|e| os("shm_open", e))?;
        rustix::fs::ftruncate(&fd, len(robots) as u64).map_err(|e| os("ftruncate", e))?;
        let lives = Self::map(&fd, robots, true).map_err(|e| os("mmap", e))?;
        lives.word(4).store(robots, Ordering::Relaxed);
        lives.word(0).store(MAGIC, Ordering::Release);
        Ok(lives)
    }

    /// Opens the lives of a run of `robots` read-only (a robot, a port worker, a bridge).
    pub fn open(prefix: &str, robots: u32) -> Result<Self, LivesError> {
        let name = name(prefix);
        let os = |what, err| LivesError::Os {
            name: name.clone(),
            what,
            err,
        };
        let fd = shm::open(name.as_str(), shm::OFlags::RDONLY, Mode::empty())
            .map_err(|e| os("shm_open", e))?;
        let size = rustix::fs::fstat(&fd).map_err(|e| os("fstat", e))?.st_size;
        if size != len(robots) as i64 {
            return Err(LivesError::Invalid {
                name,
                why: format!(
                    "{size} bytes, a run of {robots} robots needs {}",
                    len(robots)
                ),
            });
        }
        let lives = Self::map(&fd, robots, false).map_err(|e| os("mmap", e))?;
        let (magic, n) = (
            lives.word(0).load(Ordering::Acquire),
            lives.word(4).load(Ordering::Relaxed),
        );
        if magic != MAGIC || n != robots {
            return Err(LivesError::Invalid {
                name,
                why: format!("not ready or not this run's (magic {magic:#x}, robots {n})"),
            });
        }
        Ok(lives)
    }

    fn map(fd: &OwnedFd, robots: u32, writable: bool) -> rustix::io::Result<Self> {
        let prot = if writable {
            ProtFlags::READ | ProtFlags::WRITE
        } else {
            ProtFlags::READ
        };
        let len = len(robots);
        // SAFETY: a fresh shared mapping of the whole segment; unmapped in Drop only.
        let p = unsafe { mmap(std::ptr::null_mut(), len, prot, MapFlags::SHARED, fd, 0)? };
        Ok(Self {
            base: NonNull::new(p.cast()).ok_or(rustix::io::Errno::NOMEM)?,
            len,
            robots,
            writable,
        })
    }

    fn word(&self, offset: usize) -> &AtomicU32 {
        debug_assert!(offset.is_multiple_of(4) && offset + 4 <= self.len);
        // SAFETY: in bounds and aligned (page-aligned base); any bit pattern is a valid u32.
        unsafe { &*self.base.as_ptr().add(offset).cast::<AtomicU32>() }
    }

    fn robot_word(&self, id: u32) -> Option<&AtomicU32> {
        (id < self.robots).then(|| self.word(WORDS + 4 * id as usize))
    }

    /// Fleet size.
    pub fn robots(&self) -> u32 {
        self.robots
    }

    /// Robot `id`'s current life (0 for an id outside the fleet).
    pub fn life(&self, id: u32) -> u32 {
        self.robot_word(id).map_or(0, |w| w.load(Ordering::Acquire))
    }

    /// Holder only: robot `id` is now in life `life` (its services for it exist); wakes
    /// whoever waits on the word.
    ///
    /// # Panics
    /// On a read-only mapping: only the holder of the services writes lives.
    pub fn set(&self, id: u32, life: u32) {
        assert!(self.writable, "lives opened read-only");
        if let Some(w) = self.robot_word(id) {
            w.store(life, Ordering::Release);
            let _ = futex::wake(w, futex::Flags::empty(), i32::MAX as u32);
        }
    }

    /// Waits until robot `id`'s life moves from `seen`, at most `timeout`.
    pub fn wait_change(&self, id: u32, seen: u32, timeout: Duration) {
        let Some(w) = self.robot_word(id) else {
            std::thread::sleep(timeout);
            return;
        };
        let ts = rustix::time::Timespec {
            tv_sec: timeout.as_secs() as _,
            tv_nsec: timeout.subsec_nanos() as _,
        };
        // A moved word (EAGAIN), a timeout, a signal: the caller looks again either way.
        let _ = futex::wait(w, futex::Flags::empty(), seen, Some(&ts));
    }
}

impl Drop for Lives {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, unmapped once.
        let _ = unsafe { munmap(self.base.as_ptr().cast(), self.len) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    struct Unlink(String);
    impl Drop for Unlink {
        fn drop(&mut self) {
            let _ = shm::unlink(self.0.as_str());
        }
    }

    #[test]
    fn a_robot_reads_what_the_holder_writes_and_is_woken_by_it() {
        let p = crate::ipc::run_prefix(std::process::id(), rand::random::<u32>());
        let _u = Unlink(name(&p));
        let holder = Lives::create(&p, 5).unwrap();
        let robot = Lives::open(&p, 5).unwrap();
        assert_eq!((robot.life(3), robot.life(99)), (0, 0));
        let t0 = Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| {
                std::thread::sleep(Duration::from_millis(20));
                holder.set(3, 1);
            });
            while robot.life(3) == 0 && t0.elapsed() < Duration::from_secs(10) {
                robot.wait_change(3, 0, Duration::from_secs(10));
            }
        });
        assert_eq!(robot.life(3), 1);
        assert!(Lives::open(&p, 6).is_err(), "another fleet size is refused");
    }

    #[test]
    #[should_panic(expected = "read-only")]
    fn a_reader_cannot_write() {
        let p = crate::ipc::run_prefix(std::process::id(), rand::random::<u32>());
        let _u = Unlink(name(&p));
        let _holder = Lives::create(&p, 1).unwrap();
        Lives::open(&p, 1).unwrap().set(0, 1);
    }
}
