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

use crate::segment::{wait, Segment, SegmentError, Shape};
use rustix::thread::futex;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

const MAGIC: u32 = 0x5357_4c56; // "SWLV"
const WORDS: usize = 64;

/// Why the lives segment could not be made or opened.
pub type LivesError = SegmentError;

/// The shared-memory name of the lives of the run with `prefix`.
pub fn name(prefix: &str) -> String {
    format!("/{prefix}lives")
}

/// The lives segment of a run of `robots`.
fn shape(name: &str, robots: u32) -> Shape<'_> {
    Shape {
        kind: "lives",
        name,
        len: len(robots),
        header: 0,
        magic: MAGIC,
        robots,
    }
}

fn len(robots: u32) -> usize {
    WORDS + 4 * robots as usize
}

/// One run's lives, mapped: writable by their holder, read-only for robots.
pub struct Lives {
    seg: Segment,
    robots: u32,
    writable: bool,
}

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
        let seg = Segment::create(&shape(&name, robots), |_| {})?;
        Ok(Self {
            seg,
            robots,
            writable: true,
        })
    }

    /// Opens the lives of a run of `robots` read-only (a robot, a port worker, a bridge).
    pub fn open(prefix: &str, robots: u32) -> Result<Self, LivesError> {
        let name = name(prefix);
        let seg = Segment::open(&shape(&name, robots), false)?;
        Ok(Self {
            seg,
            robots,
            writable: false,
        })
    }

    fn robot_word(&self, id: u32) -> Option<&AtomicU32> {
        (id < self.robots).then(|| self.seg.word(WORDS + 4 * id as usize))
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
        wait(w, seen, timeout);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    use crate::segment::Unlink;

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
