//! A run's files: removing them once none of its processes is left, telling a live run
//! from a dead one ([`RunLock`]), keeping them private.
//!
//! iceoryx2 keeps a run's shared memory in `/dev/shm` and its service and node records
//! under its root path, every file name starting with the run's prefix. Removing them
//! is only safe when every process of the run is gone; callers make sure of that, and the
//! stale-run sweep asks the run's owner lock.

use std::os::unix::fs::{MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// Where iceoryx2 keeps files: shared memory, which holds its root path
/// ([`shared::ipc::ROOT_PATH`]) too; the walk is recursive.
pub fn iceoryx2_dirs() -> Vec<PathBuf> {
    debug_assert!(shared::ipc::ROOT_PATH.starts_with("/dev/shm/"));
    vec![PathBuf::from("/dev/shm")]
}

/// Every file (recursively) under `dirs` whose name starts with `prefix`.
pub fn files_with_prefix(dirs: &[PathBuf], prefix: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for d in dirs {
        walk(d, prefix, &mut out);
    }
    out
}

fn walk(dir: &Path, prefix: &str, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        let Ok(ft) = e.file_type() else { continue };
        if ft.is_dir() {
            walk(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            out.push(p);
        }
    }
}

/// Removes every iceoryx2 file of the run with `prefix`, and the per-node folders they
/// leave empty; returns how many files it removed.
pub fn remove_run_files(prefix: &str) -> usize {
    files_with_prefix(&iceoryx2_dirs(), prefix)
        .into_iter()
        .filter(|p| remove_with_empty_node_dir(p))
        .count()
}

fn remove_with_empty_node_dir(p: &Path) -> bool {
    let removed = std::fs::remove_file(p).is_ok();
    // iceoryx2 keeps each node's files in `nodes/<node id>/`; only an empty one goes.
    if let Some(dir) = p.parent() {
        if dir
            .parent()
            .and_then(Path::file_name)
            .is_some_and(|n| n == "nodes")
        {
            let _ = std::fs::remove_dir(dir);
        }
    }
    removed
}

/// The file of the run with `prefix` whose shared locks say the run is alive.
pub fn owner_lock_path(prefix: &str) -> PathBuf {
    PathBuf::from(format!("/dev/shm/{prefix}owner"))
}

/// A shared `flock` on the run's owner file, held while this lives. The supervisor
/// creates it before anything else of the run exists and the medium joins it, so the run
/// counts as alive until the last of the two is gone (the medium outlives a SIGKILLed
/// supervisor to clean up). A lock is the kernel's, whichever pid namespace looks.
#[derive(Debug)]
pub struct RunLock {
    _held: std::fs::File,
}

impl RunLock {
    /// Creates and locks the owner file of a new run (it appears under its name already
    /// locked, so no sweep can take it in between).
    pub fn create(prefix: &str) -> std::io::Result<Self> {
        let tmp = PathBuf::from(format!("/dev/shm/.{prefix}owner-{}", std::process::id()));
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)?;
        rustix::fs::flock(&f, rustix::fs::FlockOperation::LockShared)?;
        if let Err(e) = std::fs::rename(&tmp, owner_lock_path(prefix)) {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        Ok(Self { _held: f })
    }

    /// Joins the lock of the run with `prefix`.
    pub fn join(prefix: &str) -> std::io::Result<Self> {
        let f = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(nix::libc::O_NOFOLLOW)
            .open(owner_lock_path(prefix))?;
        rustix::fs::flock(&f, rustix::fs::FlockOperation::NonBlockingLockShared)?;
        Ok(Self { _held: f })
    }
}

/// Whether the run with `prefix`, started by process `pid`, is alive: someone holds its
/// owner lock. A run without an owner file is one of an older version: its pid decides.
pub(crate) fn run_alive(prefix: &str, pid: u32) -> bool {
    match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(nix::libc::O_NOFOLLOW)
        .open(owner_lock_path(prefix))
    {
        Ok(f) => {
            rustix::fs::flock(&f, rustix::fs::FlockOperation::NonBlockingLockExclusive).is_err()
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Path::new(&format!("/proc/{pid}")).exists()
        }
        // Unreadable: not ours to judge.
        Err(_) => true,
    }
}

/// The run prefix (`swarm_<pid>_<nonce>_`) a file name starts with.
fn prefix_of(name: &str) -> Option<String> {
    let mut parts = name.splitn(4, '_');
    let (stem, pid, nonce) = (parts.next()?, parts.next()?, parts.next()?);
    parts.next()?;
    Some(format!("{stem}_{pid}_{nonce}_"))
}

/// Removes the files of runs nobody holds any more (no process holds the run's owner
/// lock, [`RunLock`]), so a run killed with SIGKILL leaves nothing for long. Returns how
/// many files it removed.
pub fn sweep_stale_runs() -> usize {
    let mut removed = 0;
    let mut alive = std::collections::HashMap::<String, bool>::new();
    for p in files_with_prefix(&iceoryx2_dirs(), shared::ipc::PREFIX_STEM) {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let (Some(pid), Some(prefix)) = (shared::ipc::prefix_owner(&name), prefix_of(&name)) else {
            continue;
        };
        let live = *alive
            .entry(prefix.clone())
            .or_insert_with(|| run_alive(&prefix, pid));
        if !live && remove_with_empty_node_dir(&p) {
            removed += 1;
        }
    }
    removed
}

/// Makes every file of the run with `prefix` private to its owner; returns how many it
/// changed.
///
/// iceoryx2 creates its global management segment (`…node.<version>.global_mgmt`, the node
/// counter behind unique node ids) mode 0666, and a stranger who writes it breaks every
/// later node of the run (`UnableToGenerateUniqueNodeId`). A chmod would not shut out a
/// descriptor opened before it, so a small file is copied to a new mode-0600 file that
/// then replaces it (rename): whoever opened the old one holds a file nobody else reads.
/// Only the medium's node has it open when this runs (before `READY`). Files not owned
/// by this user, and links, are left alone.
///
/// A file this process holds a POSIX lock on is never opened: closing any descriptor of
/// it drops the lock, and iceoryx2's node monitor is such a lock — without it the
/// medium's node looks dead, and the dead-node cleanup after a robot's death would free
/// the medium's ports for anyone to take. Such a file is made private in place.
pub fn make_run_files_private(prefix: &str) -> std::io::Result<usize> {
    let me = std::fs::metadata("/proc/self")?.uid();
    // Only when a file needs it: it reads the fdinfo of every descriptor (ten thousand
    // at 1,000 robots), and before READY the files are private already but one.
    let mut locks = None;
    let mut changed = 0;
    for p in files_with_prefix(&iceoryx2_dirs(), prefix) {
        // Looked at before opening: most files are private already.
        let Ok(seen) = std::fs::symlink_metadata(&p) else {
            continue;
        };
        if !seen.is_file() || seen.uid() != me || seen.mode() & 0o077 == 0 {
            continue;
        }
        if locks
            .get_or_insert_with(files_this_process_locks)
            .contains(&(seen.dev(), seen.ino()))
        {
            std::fs::set_permissions(&p, std::fs::Permissions::from_mode(seen.mode() & 0o700))?;
            changed += 1;
            continue;
        }
        let Ok(file) = std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(nix::libc::O_NOFOLLOW | nix::libc::O_NONBLOCK)
            .open(&p)
        else {
            continue;
        };
        let meta = file.metadata()?;
        if !meta.is_file() || meta.uid() != me || meta.mode() & 0o077 == 0 {
            continue;
        }
        if meta.len() > 64 * 1024 {
            file.set_permissions(std::fs::Permissions::from_mode(meta.mode() & 0o700))?;
        } else {
            let bytes = std::fs::read(&p)?;
            let tmp = p.with_extension("private-tmp");
            let mut fresh = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o600)
                .open(&tmp)?;
            std::io::Write::write_all(&mut fresh, &bytes)?;
            std::fs::rename(&tmp, &p)?;
        }
        changed += 1;
    }
    Ok(changed)
}

/// The files (device, inode) this process holds a POSIX record lock on, from the
/// `lock:` lines of its descriptors' `/proc/self/fdinfo` (`lock: 1: POSIX ADVISORY WRITE
/// <pid> <major>:<minor>:<inode> 0 EOF`, the device numbers in hex; the kernel lists
/// there only the locks of this process). Not `/proc/locks`: a read of it is no snapshot,
/// and with thousands of nodes locking and unlocking a line can slip between two reads.
fn files_this_process_locks() -> std::collections::HashSet<(u64, u64)> {
    let Ok(dir) = std::fs::read_dir("/proc/self/fdinfo") else {
        return Default::default();
    };
    dir.flatten()
        .filter_map(|e| std::fs::read_to_string(e.path()).ok())
        .flat_map(|text| {
            text.lines()
                .filter_map(|l| {
                    let f: Vec<&str> = l.split_whitespace().collect();
                    // A blocked request ("->") holds nothing.
                    if f.first() != Some(&"lock:") || f.get(2) != Some(&"POSIX") {
                        return None;
                    }
                    let mut id = f.get(6)?.split(':');
                    let major = u32::from_str_radix(id.next()?, 16).ok()?;
                    let minor = u32::from_str_radix(id.next()?, 16).ok()?;
                    let inode = id.next()?.parse().ok()?;
                    Some((nix::libc::makedev(major, minor), inode))
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;

    fn lock(file: &std::fs::File) {
        // SAFETY: a plain fcntl on a descriptor we own, with a zeroed then filled flock.
        let rc = unsafe {
            let mut fl: nix::libc::flock = std::mem::zeroed();
            fl.l_type = nix::libc::F_WRLCK as _;
            fl.l_whence = nix::libc::SEEK_SET as _;
            nix::libc::fcntl(file.as_raw_fd(), nix::libc::F_SETLK, &fl)
        };
        assert_eq!(rc, 0, "F_SETLK");
    }

    #[test]
    fn a_file_this_process_locks_is_made_private_in_place_and_keeps_its_lock() {
        let prefix = format!("swarm_{}_locktest_", std::process::id());
        let locked_path = PathBuf::from(format!("/dev/shm/{prefix}monitor"));
        let plain_path = PathBuf::from(format!("/dev/shm/{prefix}plain"));
        let open = |p: &Path| {
            std::fs::OpenOptions::new()
                .read(true)
                .write(true)
                .create_new(true)
                .mode(0o644)
                .open(p)
                .unwrap()
        };
        let locked = open(&locked_path);
        let _plain = open(&plain_path);
        lock(&locked);
        let id = |p: &Path| {
            let m = std::fs::metadata(p).unwrap();
            (m.dev(), m.ino())
        };
        let (locked_id, plain_id) = (id(&locked_path), id(&plain_path));
        assert!(files_this_process_locks().contains(&locked_id));

        assert_eq!(make_run_files_private(&prefix).unwrap(), 2);

        let mode = |p: &Path| std::fs::metadata(p).unwrap().mode() & 0o777;
        assert_eq!((mode(&locked_path), mode(&plain_path)), (0o600, 0o600));
        assert_eq!(
            id(&locked_path),
            locked_id,
            "the locked file stays where it is"
        );
        assert!(
            files_this_process_locks().contains(&locked_id),
            "and keeps its lock"
        );
        assert_ne!(
            id(&plain_path),
            plain_id,
            "an unlocked one is copied and replaced"
        );
        for p in [&locked_path, &plain_path] {
            std::fs::remove_file(p).unwrap();
        }
    }
}
