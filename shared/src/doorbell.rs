//! The wake-ups of a run: futex words in one shared-memory segment.
//!
//! iceoryx2 0.10 events are Unix datagram sockets: a wake-up costs a `sendto`, an
//! `epoll_wait`, an `fcntl` and a `recvfrom`, and every robot needs two event services
//! (about 8 of the medium's 21 fds per robot). Here a wake-up is one futex word:
//!
//! - **a group of robots** (lockstep): robots wait on the word of their group of
//!   [`GROUP`]; the medium rings a group with a single `FUTEX_WAKE` as soon as the group's
//!   frames are out, so the first robots answer while it still senses for the rest;
//! - **all robots**: one word every robot may wait on (and [`Doorbell::ring_everyone`]
//!   rings it with every group, at the end of a run);
//! - **one robot** (async frames, stop frames): a word per robot;
//! - **the medium**: robots set their bit in a mail bitset (so the medium drains only the
//!   robots that sent) and count themselves in `arrived`; only the post that brings
//!   `arrived` to `expected` wakes the medium, so a lockstep tick costs the medium one
//!   wake-up, not one per robot. The supervisor wakes it after an ack.
//! - **a port worker** (big fleets, see `radio-medium`'s `ports`): when the medium's side
//!   of the robots' services lives in worker processes of [`Doorbell::robots_per_port`]
//!   robots each, a robot's post counts in its worker's `arrived` and wakes the worker
//!   instead; the worker drains the robot and forwards with [`Doorbell::post_forwarded`],
//!   which counts in the medium's `arrived`. A robot posts the same way in both cases.
//!
//! The payloads still travel over iceoryx2; a word only says "look now". Every wait is
//! bounded and callers drain what they own on every timeout, so a word written wrong by a
//! faulty process costs time, never a decision. The segment is `/dev/shm/<prefix>doorbell`
//! and goes with the run's other files.

use crate::segment::{wait, Segment, SegmentError, Shape};
use rustix::thread::futex;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

const MAGIC: u32 = 0x5357_4442; // "SWDB"
const LINE: usize = 64;
const HEADER: usize = 0; // magic, robots, robots per port worker
const ALL_ROBOTS: usize = LINE;
const MEDIUM: usize = 2 * LINE;
const ARRIVED: usize = 3 * LINE;
const EXPECTED: usize = 3 * LINE + 4;
const ROBOT_WORDS: usize = 4 * LINE;

/// Why a doorbell could not be made or opened.
pub type DoorbellError = SegmentError;

/// The shared-memory name of the doorbell of the run with `prefix`.
pub fn name(prefix: &str) -> String {
    format!("/{prefix}doorbell")
}

/// The doorbell segment of a run of `robots`, `len` bytes.
fn shape(name: &str, len: usize, robots: u32) -> Shape<'_> {
    Shape {
        kind: "doorbell",
        name,
        len,
        header: HEADER,
        magic: MAGIC,
        robots,
    }
}

/// Robots per group word: a lockstep medium wakes a group as soon as its frames are out,
/// so the first robots answer while it still senses for the rest.
pub const GROUP: u32 = 32;

fn groups(robots: u32) -> usize {
    robots.div_ceil(GROUP) as usize
}

fn group_words(robots: u32) -> usize {
    (ROBOT_WORDS + 4 * robots as usize).div_ceil(LINE) * LINE
}

/// Port workers own whole mail words, so their robot counts are multiples of this.
pub const PORT_ALIGN: u32 = 64;

/// (offset of the mail bitset, offset of the port-worker lines, total length). Group
/// words get a line each; so does every possible port worker (one per [`PORT_ALIGN`]
/// robots at most), each holding its word, `arrived` and `expected`.
fn layout(robots: u32) -> (usize, usize, usize) {
    let mail = group_words(robots) + LINE * groups(robots);
    let mail_len = 8 * (robots as usize).div_ceil(64);
    let ports = (mail + mail_len).div_ceil(LINE) * LINE;
    (
        mail,
        ports,
        ports + LINE * robots.div_ceil(PORT_ALIGN) as usize,
    )
}

/// One run's doorbell, mapped.
pub struct Doorbell {
    seg: Segment,
    mail: usize,
    ports: usize,
    robots: u32,
    /// Robots per port worker; 0 when the medium holds every robot's ports itself.
    per_port: u32,
}

impl std::fmt::Debug for Doorbell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Doorbell")
            .field("robots", &self.robots)
            .finish()
    }
}

impl Doorbell {
    /// Creates the doorbell of a run of `robots` (it must not exist yet) whose medium
    /// holds every robot's ports itself.
    pub fn create(prefix: &str, robots: u32) -> Result<Self, DoorbellError> {
        Self::create_with_ports(prefix, robots, 0)
    }

    /// Creates the doorbell of a run of `robots` whose robots' ports live in port workers
    /// of `per_port` robots each (a multiple of [`PORT_ALIGN`]; 0: no workers).
    pub fn create_with_ports(
        prefix: &str,
        robots: u32,
        per_port: u32,
    ) -> Result<Self, DoorbellError> {
        let name = name(prefix);
        let (mail, ports, len) = layout(robots);
        let shape = shape(&name, len, robots);
        if !per_port.is_multiple_of(PORT_ALIGN) {
            return Err(shape.invalid(format!(
                "{per_port} robots per port worker is not a multiple of {PORT_ALIGN}"
            )));
        }
        let seg = Segment::create(&shape, |seg| {
            seg.word(HEADER + 8).store(per_port, Ordering::Relaxed);
        })?;
        Ok(Self {
            seg,
            mail,
            ports,
            robots,
            per_port,
        })
    }

    /// Opens the doorbell the medium of a run of `robots` created.
    pub fn open(prefix: &str, robots: u32) -> Result<Self, DoorbellError> {
        let name = name(prefix);
        let (mail, ports, len) = layout(robots);
        let shape = shape(&name, len, robots);
        let seg = Segment::open(&shape, true)?;
        // Read once: a value written wrong later cannot send posts out of bounds.
        let per_port = seg.word(HEADER + 8).load(Ordering::Relaxed);
        if !per_port.is_multiple_of(PORT_ALIGN) {
            return Err(shape.invalid(format!("{per_port} robots per port worker")));
        }
        Ok(Self {
            seg,
            mail,
            ports,
            robots,
            per_port,
        })
    }

    fn word(&self, offset: usize) -> &AtomicU32 {
        debug_assert!(
            offset + 4 <= self.mail || (offset >= self.ports && offset + 4 <= self.seg.len())
        );
        self.seg.word(offset)
    }

    fn mail_word(&self, k: usize) -> &AtomicU64 {
        debug_assert!(self.mail + 8 * k + 8 <= self.seg.len());
        // SAFETY: in bounds, and aligned: the base is page-aligned and `mail` a multiple
        // of 64; any bit pattern is a valid u64.
        unsafe {
            &*self
                .seg
                .base()
                .as_ptr()
                .add(self.mail + 8 * k)
                .cast::<AtomicU64>()
        }
    }

    fn robot_word(&self, id: u32) -> Option<&AtomicU32> {
        (id < self.robots).then(|| self.word(ROBOT_WORDS + 4 * id as usize))
    }

    /// Fleet size.
    pub fn robots(&self) -> u32 {
        self.robots
    }

    /// The all-robots word now (read it before looking for frames, then wait on it).
    pub fn all_robots_seq(&self) -> u32 {
        self.word(ALL_ROBOTS).load(Ordering::Acquire)
    }

    /// Wakes every robot waiting on the all-robots word: one system call.
    pub fn ring_all_robots(&self) {
        // The kernel reads the count as an int: u32::MAX would be -1, one waiter.
        ring(self.word(ALL_ROBOTS), i32::MAX as u32);
    }

    /// Waits until the all-robots word moves from `seen`, at most `timeout`.
    pub fn wait_all_robots(&self, seen: u32, timeout: Duration) {
        wait(self.word(ALL_ROBOTS), seen, timeout);
    }

    fn group_word(&self, id: u32) -> Option<&AtomicU32> {
        (id < self.robots)
            .then(|| self.word(group_words(self.robots) + LINE * (id / GROUP) as usize))
    }

    /// The word of robot `id`'s group now (read it before looking for frames).
    pub fn group_seq(&self, id: u32) -> u32 {
        self.group_word(id).map_or(0, |w| w.load(Ordering::Acquire))
    }

    /// Wakes every robot of the group of robot `id`: one system call.
    pub fn ring_group_of(&self, id: u32) {
        if let Some(w) = self.group_word(id) {
            ring(w, i32::MAX as u32);
        }
    }

    /// Waits until the word of robot `id`'s group moves from `seen`, at most `timeout`.
    pub fn wait_group(&self, id: u32, seen: u32, timeout: Duration) {
        match self.group_word(id) {
            Some(w) => wait(w, seen, timeout),
            None => std::thread::sleep(timeout),
        }
    }

    /// Wakes every group and the all-robots word (the end of a run).
    pub fn ring_everyone(&self) {
        self.ring_all_robots();
        for g in 0..groups(self.robots) as u32 {
            self.ring_group_of(g * GROUP);
        }
    }

    /// Robot `id`'s word now.
    pub fn robot_seq(&self, id: u32) -> u32 {
        self.robot_word(id).map_or(0, |w| w.load(Ordering::Acquire))
    }

    /// Wakes robot `id`.
    pub fn ring_robot(&self, id: u32) {
        if let Some(w) = self.robot_word(id) {
            ring(w, 1);
        }
    }

    /// Waits until robot `id`'s word moves from `seen`, at most `timeout`.
    pub fn wait_robot(&self, id: u32, seen: u32, timeout: Duration) {
        match self.robot_word(id) {
            Some(w) => wait(w, seen, timeout),
            None => std::thread::sleep(timeout),
        }
    }

    /// The medium's word now (read it before draining, then wait on it).
    pub fn medium_seq(&self) -> u32 {
        self.word(MEDIUM).load(Ordering::Acquire)
    }

    /// Waits until the medium's word moves from `seen`, at most `timeout`.
    pub fn wait_medium(&self, seen: u32, timeout: Duration) {
        wait(self.word(MEDIUM), seen, timeout);
    }

    /// Wakes the medium (the supervisor, after an ack).
    pub fn ring_medium(&self) {
        ring(self.word(MEDIUM), 1);
    }

    /// Medium: the next `n` posts complete a round; the post that completes it, and every
    /// one after, wakes the medium. `n = 0`: every post wakes it.
    pub fn expect(&self, n: u32) {
        self.word(ARRIVED).store(0, Ordering::Relaxed);
        self.word(EXPECTED).store(n, Ordering::Release);
    }

    /// Robot `id`, after sending: "I sent something". Counts for the robot's port worker
    /// when there are workers, for the medium otherwise.
    pub fn post(&self, id: u32) {
        if id >= self.robots {
            return;
        }
        self.mail_word(id as usize / 64)
            .fetch_or(1 << (id % 64), Ordering::Release);
        match self.port_of(id) {
            Some(k) => {
                let line = self.port_line(k);
                if count_in(self.word(line + 4), self.word(line + 8), 1) {
                    ring(self.word(line), 1);
                }
            }
            None => {
                if count_in(self.word(ARRIVED), self.word(EXPECTED), 1) {
                    self.ring_medium();
                }
            }
        }
    }

    /// Robots per port worker; 0 when the medium holds every robot's ports itself.
    pub fn robots_per_port(&self) -> u32 {
        self.per_port
    }

    /// The port worker of robot `id`, if there are workers.
    pub fn port_of(&self, id: u32) -> Option<u32> {
        (self.per_port > 0 && id < self.robots).then(|| id / self.per_port)
    }

    fn port_line(&self, k: u32) -> usize {
        debug_assert!(k < self.robots.div_ceil(PORT_ALIGN));
        self.ports + LINE * k as usize
    }

    /// Port worker `k`'s word now (read it before draining, then wait on it).
    pub fn port_seq(&self, k: u32) -> u32 {
        self.word(self.port_line(k)).load(Ordering::Acquire)
    }

    /// Waits until port worker `k`'s word moves from `seen`, at most `timeout`.
    pub fn wait_port(&self, k: u32, seen: u32, timeout: Duration) {
        wait(self.word(self.port_line(k)), seen, timeout);
    }

    /// Wakes port worker `k` (the medium, after handing it frames).
    pub fn ring_port(&self, k: u32) {
        ring(self.word(self.port_line(k)), 1);
    }

    /// Port worker `k`: from now on the post that brings its robots' posts since the last
    /// [`Doorbell::restart_port_round`] to `n` wakes it, and every one after. `n = 0`:
    /// every post.
    pub fn expect_at_port(&self, k: u32, n: u32) {
        self.word(self.port_line(k) + 8).store(n, Ordering::Release);
    }

    /// Port worker `k`: a new round, no post counted yet.
    pub fn restart_port_round(&self, k: u32) {
        self.word(self.port_line(k) + 4).store(0, Ordering::Release);
    }

    /// Port worker: "I forwarded `m` robots' samples to the medium", counted as `m` posts.
    pub fn post_forwarded(&self, m: u32) {
        if m > 0 && count_in(self.word(ARRIVED), self.word(EXPECTED), m) {
            self.ring_medium();
        }
    }

    /// Port worker: calls `f(id)` for every robot of `range` (whole mail words) that
    /// posted since the last call.
    pub fn take_mail_of(&self, range: std::ops::Range<u32>, mut f: impl FnMut(u32)) {
        let words = range.start as usize / 64..(range.end.min(self.robots) as usize).div_ceil(64);
        for k in words {
            let mut bits = self.mail_word(k).swap(0, Ordering::Acquire);
            while bits != 0 {
                let b = bits.trailing_zeros();
                bits &= bits - 1;
                let id = 64 * k as u32 + b;
                if id < self.robots {
                    f(id);
                }
            }
        }
    }

    /// Medium: calls `f(id)` for every robot that posted since the last call.
    pub fn take_mail(&self, f: impl FnMut(u32)) {
        self.take_mail_of(0..self.robots, f);
    }
}

/// Adds `m` to `arrived`; whether that reached `expected`.
fn count_in(arrived: &AtomicU32, expected: &AtomicU32, m: u32) -> bool {
    let now = arrived.fetch_add(m, Ordering::AcqRel).wrapping_add(m);
    now >= expected.load(Ordering::Acquire)
}

fn ring(w: &AtomicU32, waiters: u32) {
    w.fetch_add(1, Ordering::Release);
    let _ = futex::wake(w, futex::Flags::empty(), waiters);
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn prefix(tag: &str) -> String {
        crate::ipc::run_prefix(std::process::id(), rand::random::<u32>()) + tag
    }

    use crate::segment::Unlink;

    #[test]
    fn mail_names_exactly_the_robots_that_posted_once_each() {
        let p = prefix("mail");
        let _u = Unlink(name(&p));
        let medium = Doorbell::create(&p, 130).unwrap();
        let robot = Doorbell::open(&p, 130).unwrap();
        for id in [0, 63, 64, 129, 129, 500] {
            robot.post(id);
        }
        let mut got = vec![];
        medium.take_mail(|i| got.push(i));
        assert_eq!(got, vec![0, 63, 64, 129]);
        got.clear();
        medium.take_mail(|i| got.push(i));
        assert!(got.is_empty());
    }

    #[test]
    fn only_the_post_that_completes_the_round_rings_the_medium() {
        let p = prefix("round");
        let _u = Unlink(name(&p));
        let bell = Doorbell::create(&p, 4).unwrap();
        bell.expect(3);
        let s0 = bell.medium_seq();
        bell.post(0);
        bell.post(1);
        assert_eq!(bell.medium_seq(), s0, "two of three: no wake-up");
        bell.post(2);
        assert_eq!(bell.medium_seq(), s0.wrapping_add(1));
        bell.post(2);
        assert_eq!(
            bell.medium_seq(),
            s0.wrapping_add(2),
            "a late post still rings"
        );
        bell.expect(0);
        bell.post(3);
        assert_eq!(
            bell.medium_seq(),
            s0.wrapping_add(3),
            "expect(0): every post"
        );
    }

    #[test]
    fn one_ring_wakes_every_waiter_and_waits_are_bounded() {
        let p = prefix("all");
        let _u = Unlink(name(&p));
        let bell = &Doorbell::create(&p, 2).unwrap();
        let t = Instant::now();
        bell.wait_all_robots(bell.all_robots_seq(), Duration::from_millis(30));
        assert!(t.elapsed() >= Duration::from_millis(25), "a wait times out");
        std::thread::scope(|sc| {
            let seen = bell.all_robots_seq();
            let waiters: Vec<_> = (0..3)
                .map(|_| {
                    sc.spawn(move || {
                        let t = Instant::now();
                        while bell.all_robots_seq() == seen && t.elapsed() < Duration::from_secs(20)
                        {
                            bell.wait_all_robots(seen, Duration::from_secs(20));
                        }
                        t.elapsed()
                    })
                })
                .collect();
            bell.ring_all_robots();
            for w in waiters {
                // Without the wake every waiter sits out its 20 s bound.
                assert!(
                    w.join().unwrap() < Duration::from_secs(10),
                    "woken by the ring"
                );
            }
        });
    }

    #[test]
    fn a_group_ring_moves_its_group_only_and_everyone_moves_all() {
        let p = prefix("groups");
        let _u = Unlink(name(&p));
        let n = 2 * GROUP + 5;
        let bell = Doorbell::create(&p, n).unwrap();
        let before: Vec<u32> = (0..n).map(|i| bell.group_seq(i)).collect();
        bell.ring_group_of(GROUP + 3);
        for i in 0..n {
            let moved = bell.group_seq(i) != before[i as usize];
            assert_eq!(moved, (GROUP..2 * GROUP).contains(&i), "robot {i}");
        }
        let (all, robot) = (bell.all_robots_seq(), bell.robot_seq(n - 1));
        bell.ring_everyone();
        assert!((0..n).all(|i| bell.group_seq(i) != before[i as usize]));
        assert_ne!(bell.all_robots_seq(), all);
        assert_eq!(
            bell.robot_seq(n - 1),
            robot,
            "robot words are rung one by one"
        );
        assert_eq!(bell.group_seq(n), 0, "no group past the fleet");
    }

    #[test]
    fn with_port_workers_a_robot_wakes_its_worker_and_the_worker_the_medium() {
        let p = prefix("ports");
        let _u = Unlink(name(&p));
        let n = 3 * PORT_ALIGN;
        assert!(Doorbell::create_with_ports(&p, n, 65).is_err());
        let medium = Doorbell::create_with_ports(&p, n, 2 * PORT_ALIGN).unwrap();
        let robot = Doorbell::open(&p, n).unwrap();
        assert_eq!(robot.robots_per_port(), 2 * PORT_ALIGN);
        assert_eq!(robot.port_of(2 * PORT_ALIGN), Some(1));
        medium.expect(2);
        medium.restart_port_round(1);
        medium.expect_at_port(1, 2);
        let (m0, w0, w1) = (medium.medium_seq(), medium.port_seq(0), medium.port_seq(1));
        robot.post(2 * PORT_ALIGN);
        assert_eq!(medium.port_seq(1), w1, "one of two: no wake-up");
        robot.post(2 * PORT_ALIGN + 1);
        assert_eq!(medium.port_seq(1), w1.wrapping_add(1));
        assert_eq!(medium.port_seq(0), w0, "another worker's word stays");
        assert_eq!(medium.medium_seq(), m0, "robots never ring the medium then");
        let mut got = vec![];
        medium.take_mail_of(2 * PORT_ALIGN..n, |i| got.push(i));
        assert_eq!(got, vec![2 * PORT_ALIGN, 2 * PORT_ALIGN + 1]);
        medium.post_forwarded(1);
        assert_eq!(medium.medium_seq(), m0);
        medium.post_forwarded(1);
        assert_eq!(medium.medium_seq(), m0.wrapping_add(1));
        medium.post_forwarded(0);
        assert_eq!(medium.medium_seq(), m0.wrapping_add(1), "nothing forwarded");
    }

    #[test]
    fn a_segment_of_another_size_or_not_yet_made_is_refused() {
        let p = prefix("size");
        let _u = Unlink(name(&p));
        assert!(matches!(
            Doorbell::open(&p, 3),
            Err(DoorbellError::Os { .. })
        ));
        let _bell = Doorbell::create(&p, 3).unwrap();
        let e = Doorbell::open(&p, 200).unwrap_err().to_string();
        assert!(e.contains("200 robots"), "{e}");
        assert!(Doorbell::create(&p, 3).is_err(), "never two for one run");
        assert!(Doorbell::open(&p, 3).is_ok());
    }
}
