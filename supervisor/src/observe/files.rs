//! Opening the files a reader is pointed at (`serve`, `render`, `replay`, `sweep merge`):
//! they are hostile until proven otherwise.
//!
//! A [`Folder`] is opened once; what is inside it is opened by name relative to that
//! descriptor (`openat`), one component at a time, with `O_NOFOLLOW`: a symbolic link is
//! never followed, so no path trick reaches outside. Only regular files are read: the
//! type is checked before opening (`fstatat` without following) and again on the open
//! descriptor (`fstat`), and the open itself is non-blocking, so a FIFO, a device or a
//! socket costs one refusal and never a hung thread. The one link a reader follows is a
//! run's own `recording.swarm` as `--record` leaves it ([`Folder::recording`]): an
//! absolute path whose every component is a real folder and whose end is a regular file.
//! Reads are bounded ([`read_capped`]).
//!
//! A run's writer holds an exclusive `flock` on its run folder while it runs
//! ([`RunFolderLock`]); a reader asks with [`Folder::held`] (a non-blocking shared lock,
//! released at once), so "running" is what the kernel says, never a guess from which
//! files exist.

use rustix::fs::{AtFlags, FileType, FlockOperation, Mode, OFlags};
use std::ffi::OsStr;
use std::fmt;
use std::fs::File;
use std::io::Read;
use std::os::fd::OwnedFd;
use std::os::unix::ffi::OsStrExt;
use std::path::{Component, Path, PathBuf};
use std::time::{Duration, Instant};

/// Why a file or folder was not opened.
#[derive(Debug)]
pub enum OpenError {
    /// Nothing of that name.
    Missing,
    /// A symbolic link where none may be.
    Link,
    /// Something other than what was asked for: its kind ("a FIFO", "a folder", ...).
    Kind(&'static str),
    /// A name that is not one plain path component.
    BadName,
    /// Larger than the reader accepts, bytes.
    TooLarge(u64),
    /// The system refused (permissions, I/O).
    Io(std::io::Error),
}

impl fmt::Display for OpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Missing => write!(f, "does not exist"),
            Self::Link => write!(f, "is a symbolic link (not followed)"),
            Self::Kind(k) => write!(f, "is {k}"),
            Self::BadName => write!(f, "is not a plain file name"),
            Self::TooLarge(cap) => write!(f, "is larger than the {cap} bytes read at most"),
            Self::Io(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for OpenError {}

impl From<rustix::io::Errno> for OpenError {
    fn from(e: rustix::io::Errno) -> Self {
        match e {
            rustix::io::Errno::NOENT => Self::Missing,
            // O_NOFOLLOW on a link: ELOOP; O_DIRECTORY|O_NOFOLLOW on a link: ENOTDIR.
            rustix::io::Errno::LOOP => Self::Link,
            e => Self::Io(e.into()),
        }
    }
}

/// The kind of a file, as a phrase.
pub fn kind_name(t: FileType) -> &'static str {
    match t {
        FileType::RegularFile => "a regular file",
        FileType::Directory => "a folder",
        FileType::Symlink => "a symbolic link",
        FileType::Fifo => "a FIFO",
        FileType::Socket => "a socket",
        FileType::CharacterDevice => "a character device",
        FileType::BlockDevice => "a block device",
        _ => "a special file",
    }
}

/// One plain component: not empty, no `/`, not `.` or `..`, no NUL.
pub fn plain_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && !name.contains(['/', '\0'])
        && name.len() <= 255
}

const READ_FLAGS: OFlags = OFlags::RDONLY
    .union(OFlags::NOFOLLOW)
    .union(OFlags::NONBLOCK)
    .union(OFlags::CLOEXEC)
    .union(OFlags::NOCTTY);
const DIR_FLAGS: OFlags = OFlags::RDONLY
    .union(OFlags::DIRECTORY)
    .union(OFlags::NOFOLLOW)
    .union(OFlags::CLOEXEC);

/// A folder opened once; everything inside is opened relative to it.
#[derive(Debug)]
pub struct Folder {
    fd: OwnedFd,
    path: PathBuf,
}

impl Folder {
    /// The folder at `path` as the user named it (links in the path the user typed are
    /// followed: that is the user's choice). Not a folder: [`OpenError::Kind`].
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let fd = rustix::fs::open(
            path,
            OFlags::RDONLY | OFlags::CLOEXEC | OFlags::NONBLOCK | OFlags::NOCTTY,
            Mode::empty(),
        )?;
        let t = FileType::from_raw_mode(rustix::fs::fstat(&fd)?.st_mode);
        if t != FileType::Directory {
            return Err(OpenError::Kind(kind_name(t)));
        }
        Ok(Self {
            fd,
            path: path.to_path_buf(),
        })
    }

    /// The path it was opened by (for messages).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The type of `name` inside, without following a link.
    fn type_of(&self, name: &str) -> Result<FileType, OpenError> {
        if !plain_name(name) {
            return Err(OpenError::BadName);
        }
        let st = rustix::fs::statat(&self.fd, name, AtFlags::SYMLINK_NOFOLLOW)?;
        Ok(FileType::from_raw_mode(st.st_mode))
    }

    /// The folder `name` directly inside, not through a link.
    pub fn folder(&self, name: &str) -> Result<Folder, OpenError> {
        match self.type_of(name)? {
            FileType::Directory => {}
            FileType::Symlink => return Err(OpenError::Link),
            t => return Err(OpenError::Kind(kind_name(t))),
        }
        let fd = rustix::fs::openat(&self.fd, name, DIR_FLAGS, Mode::empty()).map_err(|e| {
            if e == rustix::io::Errno::NOTDIR {
                OpenError::Link
            } else {
                e.into()
            }
        })?;
        Ok(Folder {
            fd,
            path: self.path.join(name),
        })
    }

    /// The regular file `name` directly inside, not through a link; never blocks.
    pub fn file(&self, name: &str) -> Result<File, OpenError> {
        match self.type_of(name)? {
            FileType::RegularFile => {}
            FileType::Symlink => return Err(OpenError::Link),
            t => return Err(OpenError::Kind(kind_name(t))),
        }
        regular(rustix::fs::openat(
            &self.fd,
            name,
            READ_FLAGS,
            Mode::empty(),
        )?)
    }

    /// A run's recording `name`: a regular file inside, or the link `--record FILE`
    /// leaves there, which is followed only when it names an absolute path through real
    /// folders (no further link) to a regular file.
    pub fn recording(&self, name: &str) -> Result<File, OpenError> {
        match self.type_of(name)? {
            FileType::Symlink => {}
            _ => return self.file(name),
        }
        let target = rustix::fs::readlinkat(&self.fd, name, Vec::new())?;
        let target = Path::new(OsStr::from_bytes(target.as_bytes()));
        // `--record` links to the file's absolute path; a relative link is someone else's.
        if !target.is_absolute() {
            return Err(OpenError::Link);
        }
        open_without_links(target)
    }

    /// The plain names of the folders directly inside (links and other files left out).
    pub fn folders(&self) -> Result<Vec<String>, OpenError> {
        let mut out = Vec::new();
        for e in rustix::fs::Dir::read_from(&self.fd)? {
            let e = e?;
            let Some(name) = e.file_name().to_str().ok().filter(|n| plain_name(n)) else {
                continue;
            };
            // Some file systems leave the type out of the entry: ask without following.
            let t = match e.file_type() {
                FileType::Unknown => self.type_of(name).unwrap_or(FileType::Unknown),
                t => t,
            };
            if t == FileType::Directory {
                out.push(name.to_string());
            }
        }
        Ok(out)
    }

    /// Whether a writer holds this folder ([`RunFolderLock`]): a non-blocking shared
    /// lock is refused exactly while it does. The probe's lock is dropped at once.
    pub fn held(&self) -> bool {
        let Ok(fd) = rustix::fs::openat(&self.fd, ".", DIR_FLAGS, Mode::empty()) else {
            return false;
        };
        rustix::fs::flock(&fd, FlockOperation::NonBlockingLockShared).is_err()
    }
}

/// Opens an absolute path component by component with `O_NOFOLLOW`, refusing any link,
/// and only a regular file at its end.
pub fn open_without_links(path: &Path) -> Result<File, OpenError> {
    if !path.is_absolute() {
        return Err(OpenError::BadName);
    }
    let mut dir = rustix::fs::open("/", DIR_FLAGS, Mode::empty())?;
    let parts: Vec<&OsStr> = path
        .components()
        .filter_map(|c| match c {
            Component::Normal(n) => Some(Ok(n)),
            Component::RootDir | Component::CurDir => None,
            Component::ParentDir | Component::Prefix(_) => Some(Err(OpenError::BadName)),
        })
        .collect::<Result<_, _>>()?;
    let Some((last, folders)) = parts.split_last() else {
        return Err(OpenError::Kind("a folder"));
    };
    for part in folders {
        dir = rustix::fs::openat(&dir, *part, DIR_FLAGS, Mode::empty()).map_err(|e| {
            if e == rustix::io::Errno::NOTDIR {
                OpenError::Link
            } else {
                e.into()
            }
        })?;
    }
    let st = rustix::fs::statat(&dir, *last, AtFlags::SYMLINK_NOFOLLOW)?;
    match FileType::from_raw_mode(st.st_mode) {
        FileType::RegularFile => {}
        FileType::Symlink => return Err(OpenError::Link),
        t => return Err(OpenError::Kind(kind_name(t))),
    }
    regular(rustix::fs::openat(&dir, *last, READ_FLAGS, Mode::empty())?)
}

/// A file the user named on the command line (links followed: the user chose the path),
/// only if it is a regular file; the open never blocks, so a FIFO is refused, not waited on.
pub fn open_named(path: &Path) -> Result<File, OpenError> {
    let fd = rustix::fs::open(
        path,
        OFlags::RDONLY | OFlags::NONBLOCK | OFlags::CLOEXEC | OFlags::NOCTTY,
        Mode::empty(),
    )?;
    regular(fd)
}

/// The descriptor as a blocking `File` if it is a regular file.
fn regular(fd: OwnedFd) -> Result<File, OpenError> {
    let t = FileType::from_raw_mode(rustix::fs::fstat(&fd)?.st_mode);
    if t != FileType::RegularFile {
        return Err(OpenError::Kind(kind_name(t)));
    }
    let flags = rustix::fs::fcntl_getfl(&fd)?;
    rustix::fs::fcntl_setfl(&fd, flags - OFlags::NONBLOCK)?;
    Ok(File::from(fd))
}

/// The whole of `file` if it holds at most `cap` bytes.
pub fn read_capped(file: File, cap: u64) -> Result<Vec<u8>, OpenError> {
    let mut buf = Vec::new();
    file.take(cap + 1)
        .read_to_end(&mut buf)
        .map_err(OpenError::Io)?;
    if buf.len() as u64 > cap {
        return Err(OpenError::TooLarge(cap));
    }
    Ok(buf)
}

/// The exclusive lock a run's writer holds on its run folder while it runs: readers see
/// the run as running exactly while it is held (the kernel drops it when the process
/// ends, however it ends).
#[derive(Debug)]
pub struct RunFolderLock {
    _held: Option<OwnedFd>,
}

impl RunFolderLock {
    /// Locks `dir`. A reader's probe holds a shared lock for an instant, so this waits up
    /// to a second for those; a writer holding it is an error. A file system without
    /// `flock` (some network ones) costs only the live flag: a warning, and the run goes on.
    pub fn take(dir: &Path) -> std::io::Result<Self> {
        let fd = rustix::fs::open(
            dir,
            OFlags::RDONLY | OFlags::DIRECTORY | OFlags::CLOEXEC,
            Mode::empty(),
        )?;
        let t0 = Instant::now();
        loop {
            match rustix::fs::flock(&fd, FlockOperation::NonBlockingLockExclusive) {
                Ok(()) => return Ok(Self { _held: Some(fd) }),
                Err(rustix::io::Errno::WOULDBLOCK) if t0.elapsed() < Duration::from_secs(1) => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(rustix::io::Errno::WOULDBLOCK) => {
                    return Err(std::io::Error::other(
                        "another process is writing a run in this folder",
                    ))
                }
                Err(e) => {
                    tracing::warn!(
                        "{}: cannot lock the run folder ({e}); viewers will not see the run as live",
                        dir.display()
                    );
                    return Ok(Self { _held: None });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("files-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn only_regular_files_inside_are_opened_and_links_never_followed() {
        let d = scratch("kinds");
        std::fs::write(d.join("plain"), b"ok").unwrap();
        std::fs::create_dir(d.join("sub")).unwrap();
        std::os::unix::fs::symlink("/etc/passwd", d.join("out")).unwrap();
        std::os::unix::fs::symlink("plain", d.join("in")).unwrap();
        std::os::unix::fs::symlink("sub", d.join("sublink")).unwrap();
        rustix::fs::mknodat(
            rustix::fs::CWD,
            d.join("fifo").as_path(),
            FileType::Fifo,
            Mode::from_raw_mode(0o600),
            0,
        )
        .unwrap();
        let f = Folder::open(&d).unwrap();
        assert_eq!(read_capped(f.file("plain").unwrap(), 10).unwrap(), b"ok");
        assert!(matches!(
            read_capped(f.file("plain").unwrap(), 1),
            Err(OpenError::TooLarge(1))
        ));
        for name in ["out", "in"] {
            assert!(matches!(f.file(name), Err(OpenError::Link)), "{name}");
        }
        assert!(matches!(f.folder("sublink"), Err(OpenError::Link)));
        assert!(matches!(f.file("fifo"), Err(OpenError::Kind("a FIFO"))));
        assert!(matches!(f.file("sub"), Err(OpenError::Kind("a folder"))));
        assert!(matches!(f.file("nope"), Err(OpenError::Missing)));
        for bad in ["..", ".", "sub/../plain", ""] {
            assert!(matches!(f.file(bad), Err(OpenError::BadName)), "{bad}");
        }
        assert_eq!(f.folders().unwrap(), vec!["sub".to_string()]);
        // A recording link is followed only to a regular file through no other link.
        std::os::unix::fs::symlink(d.join("plain"), d.join("rec-ok")).unwrap();
        std::os::unix::fs::symlink(d.join("in"), d.join("rec-chain")).unwrap();
        std::os::unix::fs::symlink(d.join("fifo"), d.join("rec-fifo")).unwrap();
        std::os::unix::fs::symlink(d.join("sublink").join("x"), d.join("rec-dirlink")).unwrap();
        std::os::unix::fs::symlink("/dev/zero", d.join("rec-dev")).unwrap();
        assert!(f.recording("rec-ok").is_ok());
        assert!(f.recording("plain").is_ok());
        assert!(matches!(f.recording("rec-chain"), Err(OpenError::Link)));
        assert!(matches!(f.recording("rec-dirlink"), Err(OpenError::Link)));
        assert!(matches!(
            f.recording("rec-fifo"),
            Err(OpenError::Kind("a FIFO"))
        ));
        assert!(matches!(
            f.recording("rec-dev"),
            Err(OpenError::Kind("a character device"))
        ));
        assert!(
            matches!(f.recording("in"), Err(OpenError::Link)),
            "a relative link is not one --record wrote"
        );
        assert!(matches!(
            open_named(&d.join("fifo")),
            Err(OpenError::Kind("a FIFO"))
        ));
        assert!(matches!(
            open_named(Path::new("/dev/zero")),
            Err(OpenError::Kind("a character device"))
        ));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_run_folder_is_held_exactly_while_its_lock_is() {
        let d = scratch("lock");
        let f = Folder::open(&d).unwrap();
        assert!(!f.held());
        let lock = RunFolderLock::take(&d).unwrap();
        assert!(f.held());
        assert!(RunFolderLock::take(&d).is_err(), "a second writer");
        drop(lock);
        assert!(!f.held());
        let _ = std::fs::remove_dir_all(&d);
    }
}
