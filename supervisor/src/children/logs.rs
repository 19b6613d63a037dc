//! Every robot's output in its own file: `logs/robot-<id>.log`, bounded, the tail kept.
//!
//! A robot's stdout and stderr are one pipe whose other end this process reads on a
//! thread of its own (one `epoll` over every robot's pipe: it wakes for the pipes that
//! have something, never scans the fleet's; robots rarely print, so it rarely wakes). What arrives is appended to the robot's file; when the file passes
//! [`LOG_LIMIT`] it is cut to its newest half, from a line start, under a line that says
//! how much was dropped. So nothing a controller prints reaches the supervisor's
//! terminal, two robots' lines never mix, and a robot that prints 100 MB costs its own
//! time (its writes wait for the pipe) and one bounded file.

use nix::sys::epoll::{Epoll, EpollCreateFlags, EpollEvent, EpollFlags, EpollTimeout};
use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Seek, SeekFrom, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// A robot's log file is cut back to half of this when it grows past it, bytes.
pub const LOG_LIMIT: u64 = 1 << 20;

/// Where robot `id`'s output goes in the run's log folder.
pub fn log_path(dir: &Path, id: u32) -> PathBuf {
    dir.join(format!("robot-{id}.log"))
}

struct Pipe {
    id: u32,
    fd: std::fs::File,
}

#[derive(Default)]
struct State {
    /// Pipes registered, not yet polled.
    new: Vec<Pipe>,
    /// Robots with a pipe still open (a respawned robot may have two for a moment).
    open: BTreeMap<u32, u32>,
    stop: bool,
}

struct Shared {
    state: Mutex<State>,
    closed: Condvar,
}

/// The log keeper of one run.
pub struct RobotLogs {
    dir: PathBuf,
    shared: Arc<Shared>,
    /// Written to wake the thread when a pipe is registered or the keeper stops.
    wake: std::fs::File,
    thread: Option<JoinHandle<()>>,
}

impl RobotLogs {
    /// Starts the keeper of the run whose log folder is `dir` (created if needed).
    pub fn start(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let (rx, tx) = nix::unistd::pipe2(nix::fcntl::OFlag::O_CLOEXEC)?;
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            closed: Condvar::new(),
        });
        let s = Arc::clone(&shared);
        let d = dir.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("robot-logs".into())
            .spawn(move || keep(&d, &s, std::fs::File::from(rx)))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            shared,
            wake: std::fs::File::from(tx),
            thread: Some(thread),
        })
    }

    /// The run's log folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// A new pipe for robot `id`'s output: the end to give the process as stdout and
    /// stderr (close-on-exec is off for it only once it is dup'ed onto them).
    pub fn pipe_for(&self, id: u32) -> std::io::Result<OwnedFd> {
        let (rx, tx) = nix::unistd::pipe2(nix::fcntl::OFlag::O_CLOEXEC)?;
        let mut st = self.lock();
        st.new.push(Pipe {
            id,
            fd: std::fs::File::from(rx),
        });
        *st.open.entry(id).or_default() += 1;
        drop(st);
        let _ = (&self.wake).write(&[1]);
        Ok(tx)
    }

    /// Waits up to `limit` until every pipe of robot `id` is closed and read to its end
    /// (its process, and anything it started, has exited): then its file is complete.
    pub fn wait_closed(&self, id: u32, limit: Duration) -> bool {
        let end = Instant::now() + limit;
        let mut st = self.lock();
        while st.open.get(&id).is_some_and(|&n| n > 0) {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            st = self
                .shared
                .closed
                .wait_timeout(st, left)
                .map_or_else(|e| e.into_inner().0, |r| r.0);
        }
        true
    }

    /// The traceback robot `id` wrote last to its log (it can open no file in its box),
    /// once its pipes closed (up to `limit`), appended to `robot-<id>.traceback` in the
    /// log folder too. The one reader of a robot's traceback, a host agent's too.
    pub fn take_traceback(&self, id: u32, limit: Duration) -> Option<String> {
        self.wait_closed(id, limit);
        let log = std::fs::read_to_string(log_path(&self.dir, id)).ok()?;
        let marker = robot_agent::process::traceback_marker(id);
        let start = log
            .rfind(&format!("\n{marker}"))
            .map(|i| i + 1)
            .or_else(|| log.starts_with(&marker).then_some(0))?;
        let text = &log[start..];
        if let Err(e) = robot_agent::process::append_traceback(&self.dir, id, text) {
            tracing::warn!(robot = id, "cannot keep the traceback: {e}");
        }
        Some(text.to_string())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.shared.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl Drop for RobotLogs {
    /// Takes what the pipes still hold (their writers are gone by now), then stops.
    fn drop(&mut self) {
        self.lock().stop = true;
        let _ = (&self.wake).write(&[1]);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Sizes of the files written so far, by robot.
type Sizes = BTreeMap<u32, u64>;

fn keep(dir: &Path, shared: &Shared, mut wake: std::fs::File) {
    // The wake pipe is key 0; each robot pipe has a key of its own, never reused.
    let Ok(epoll) = Epoll::new(EpollCreateFlags::EPOLL_CLOEXEC).and_then(|e| {
        e.add(&wake, EpollEvent::new(EpollFlags::EPOLLIN, 0))
            .map(|()| e)
    }) else {
        tracing::warn!("robot logs: no epoll: robots' output is not kept");
        return;
    };
    let mut pipes: HashMap<u64, Pipe> = HashMap::new();
    let mut next_key = 1u64;
    let mut sizes = Sizes::new();
    let mut buf = vec![0u8; 64 * 1024];
    let mut events = vec![EpollEvent::empty(); 256];
    loop {
        let (new, stop) = {
            let mut st = shared.state.lock().unwrap_or_else(|e| e.into_inner());
            (std::mem::take(&mut st.new), st.stop)
        };
        for p in new {
            let key = next_key;
            next_key += 1;
            if epoll
                .add(&p.fd, EpollEvent::new(EpollFlags::EPOLLIN, key))
                .is_ok()
            {
                pipes.insert(key, p);
            } else {
                closed(shared, p.id);
            }
        }
        if stop {
            // Whatever is buffered, without waiting for writers that may never close.
            for p in pipes.values_mut() {
                let _ = nix::fcntl::fcntl(
                    p.fd.as_fd(),
                    nix::fcntl::FcntlArg::F_SETFL(nix::fcntl::OFlag::O_NONBLOCK),
                );
                while let Ok(n @ 1..) = p.fd.read(&mut buf) {
                    append(dir, p.id, &buf[..n], &mut sizes);
                }
            }
            return;
        }
        let n = match epoll.wait(&mut events, EpollTimeout::from(1000u16)) {
            Ok(n) => n,
            Err(_) => continue,
        };
        for ev in &events[..n] {
            let key = ev.data();
            if key == 0 {
                let _ = wake.read(&mut buf);
                continue;
            }
            let Some(p) = pipes.get_mut(&key) else {
                continue;
            };
            match p.fd.read(&mut buf) {
                Ok(n @ 1..) => append(dir, p.id, &buf[..n], &mut sizes),
                Ok(0) | Err(_) => {
                    if let Some(p) = pipes.remove(&key) {
                        let _ = epoll.delete(&p.fd);
                        closed(shared, p.id);
                    }
                }
            }
        }
    }
}

/// One pipe of robot `id` is closed and read to its end.
fn closed(shared: &Shared, id: u32) {
    let mut st = shared.state.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(n) = st.open.get_mut(&id) {
        *n = n.saturating_sub(1);
    }
    shared.closed.notify_all();
}

/// Appends `bytes` to robot `id`'s file, cutting it back when it passes the limit.
fn append(dir: &Path, id: u32, bytes: &[u8], sizes: &mut Sizes) {
    let path = log_path(dir, id);
    let size = sizes
        .entry(id)
        .or_insert_with(|| std::fs::metadata(&path).map_or(0, |m| m.len()));
    let written = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(bytes));
    if written.is_err() {
        return;
    }
    *size += bytes.len() as u64;
    if *size > LOG_LIMIT {
        if let Ok(kept) = cut_to_tail(&path, *size, LOG_LIMIT / 2) {
            *size = kept;
        }
    }
}

/// Keeps the newest `keep` bytes of the file of `size` bytes at `path`, from the first
/// line start in them, under a line saying how much was dropped; the new size.
fn cut_to_tail(path: &Path, size: u64, keep: u64) -> std::io::Result<u64> {
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)?;
    f.seek(SeekFrom::Start(size.saturating_sub(keep)))?;
    let mut tail = Vec::with_capacity(keep as usize);
    f.read_to_end(&mut tail)?;
    let from = tail.iter().position(|&b| b == b'\n').map_or(0, |i| i + 1);
    let dropped = size - (tail.len() - from) as u64;
    let mut text =
        format!("[… {dropped} earlier bytes of this robot's output dropped …]\n").into_bytes();
    text.extend_from_slice(&tail[from..]);
    f.set_len(0)?;
    f.seek(SeekFrom::Start(0))?;
    f.write_all(&text)?;
    Ok(text.len() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_past_the_limit_keeps_its_newest_lines_under_a_note() {
        let dir = std::env::temp_dir().join(format!("robot-logs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.log");
        let text: String = (0..1000).map(|i| format!("line {i}\n")).collect();
        std::fs::write(&p, &text).unwrap();
        let n = cut_to_tail(&p, text.len() as u64, 100).unwrap();
        let kept = std::fs::read_to_string(&p).unwrap();
        assert_eq!(n, kept.len() as u64);
        assert!(kept.starts_with("[… "), "{kept}");
        assert!(kept.ends_with("line 999\n"));
        assert!(kept.lines().skip(1).all(|l| l.starts_with("line ")));
        assert!(kept.len() < 200);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn what_a_child_prints_reaches_its_file_and_nothing_else() {
        let dir = std::env::temp_dir().join(format!("robot-logs-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let logs = RobotLogs::start(&dir).unwrap();
        let fd = logs.pipe_for(7).unwrap();
        let mut child = std::process::Command::new("sh")
            .args(["-c", "echo out; echo err >&2"])
            .stdout(std::process::Stdio::from(fd.try_clone().unwrap()))
            .stderr(std::process::Stdio::from(fd))
            .spawn()
            .unwrap();
        child.wait().unwrap();
        assert!(logs.wait_closed(7, Duration::from_secs(10)));
        let text = std::fs::read_to_string(log_path(&dir, 7)).unwrap();
        assert_eq!(text, "out\nerr\n");
        drop(logs);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
