//! The box a robot process enters before its controller runs its first line.
//!
//! A robot opens everything it needs first — its node, its `frame/<id>` subscriber and
//! `action/<id>` publisher (iceoryx2 maps their segments at creation), the doorbell —
//! and then enters the box, which the process can never leave:
//!
//! - `no_new_privs`, and every capability dropped (a robot run as root keeps none);
//! - Landlock: no file may be opened, created, removed or executed, no TCP port bound or
//!   connected, no signal sent and no abstract Unix socket reached outside the box; the
//!   only exception is reading (never writing) the folders a Python controller imports
//!   from (its own folder and the interpreter's `sys.path`). So nothing of `/dev/shm`
//!   (another robot's segments, the truth snapshot) and nothing of another run can be
//!   opened: what the robot holds is what it opened before the box;
//! - seccomp: no new process (`fork`, `vfork`, `clone` without `CLONE_THREAD`, `execve`;
//!   threads stay allowed) unless the scenario allows robot processes; no truncation of
//!   any file (the doorbell and the segments the robot holds are `MAP_SHARED`: truncating
//!   one would be a SIGBUS in the medium); no sockets, no `ptrace`, no mounts or
//!   namespaces, no `open_by_handle_at` (which would bypass the path rules for root),
//!   no `io_uring`, no kernel modules, `bpf` or `perf_event_open`.
//!
//! What it cannot do: bound CPU time (the lockstep deadline does that: a robot that
//! spins misses its ticks), memory (a cgroup could; the run's has no limits), or what
//! the robot writes through the mappings it holds (its own ports and the doorbell's
//! words: the medium validates every sample and bounds every wait).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

/// What a robot's box lets through beyond its ports.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Policy {
    /// Folders (and files) the controller may read: a Python controller's folder and its
    /// interpreter's import path. Empty for a Rust controller.
    pub read: Vec<PathBuf>,
    /// Whether the controller may start processes (the scenario's `robot_processes`).
    pub processes: bool,
}

/// How much of the box the kernel enforced.
#[derive(Debug, PartialEq, Eq)]
pub struct Entered {
    /// Landlock: fully, partially (an older ABI), or not at all (the kernel has none).
    pub landlock: landlock::RulesetStatus,
}

/// Why the box could not be entered; the robot does not run unboxed.
#[derive(Debug, thiserror::Error)]
pub enum SandboxError {
    /// `prctl` or `capset` failed.
    #[error("{what}: {err}")]
    Os {
        /// The call.
        what: &'static str,
        /// The error.
        err: std::io::Error,
    },
    /// Landlock refused the ruleset.
    #[error("landlock: {0}")]
    Landlock(#[from] landlock::RulesetError),
    /// seccomp refused the filter.
    #[error("seccomp: {0}")]
    Seccomp(#[from] seccompiler::Error),
}

impl From<seccompiler::BackendError> for SandboxError {
    fn from(e: seccompiler::BackendError) -> Self {
        Self::Seccomp(e.into())
    }
}

/// Enters the box for good (this thread and every thread it starts later; call it
/// while the process has one thread). In a child of a fork server the filters every
/// robot shares are in place already ([`enter_shared`]): only its own part is added.
pub fn enter(policy: &Policy) -> Result<Entered, SandboxError> {
    if !SHARED_ENTERED.load(Ordering::Relaxed) {
        enter_shared()?;
    }
    drop_capabilities()?;
    let landlock = landlock_rules(&policy.read)?;
    match OWN_FILTERS.get() {
        Some(f) => apply(&f[usize::from(policy.processes)])?,
        None => apply(&own_filter(policy.processes)?)?,
    }
    Ok(Entered { landlock })
}

/// The robots' own filters ([`own_filter`], without and with processes), compiled once
/// by a fork server ([`compile_own_filters`]) rather than once in each robot.
static OWN_FILTERS: std::sync::OnceLock<[Filter; 2]> = std::sync::OnceLock::new();

/// Compiles the filters each robot adds to the shared ones, for the robots this process
/// will fork (a fork server).
pub fn compile_own_filters() -> Result<(), SandboxError> {
    let _ = OWN_FILTERS.set([own_filter(false)?, own_filter(true)?]);
    Ok(())
}

/// Whether this process (or the fork server it was forked from) entered the part of
/// the box every robot shares.
static SHARED_ENTERED: AtomicBool = AtomicBool::new(false);

/// The part of the box every robot shares — `no_new_privs` and the system calls no
/// robot may make — for good. A fork server enters it once, before it forks its
/// robots, which inherit it: the kernel checks a filter against every system call
/// number when it is installed (measured: about a sixth of a forked robot's start-up
/// CPU when each robot installed the whole filter itself).
pub fn enter_shared() -> Result<(), SandboxError> {
    rustix::thread::set_no_new_privs(true).map_err(|e| SandboxError::Os {
        what: "PR_SET_NO_NEW_PRIVS",
        err: e.into(),
    })?;
    let (deny, clone3) = shared_filters()?;
    apply(&deny)?;
    apply(&clone3)?;
    SHARED_ENTERED.store(true, Ordering::Relaxed);
    Ok(())
}

fn drop_capabilities() -> Result<(), SandboxError> {
    use rustix::thread::{set_capabilities, CapabilitySet, CapabilitySets};
    set_capabilities(
        None,
        CapabilitySets {
            effective: CapabilitySet::empty(),
            permitted: CapabilitySet::empty(),
            inheritable: CapabilitySet::empty(),
        },
    )
    .map_err(|e| SandboxError::Os {
        what: "capset",
        err: e.into(),
    })
}

fn landlock_rules(read: &[PathBuf]) -> Result<landlock::RulesetStatus, SandboxError> {
    use landlock::{
        Access, AccessFs, AccessNet, PathBeneath, PathFd, Ruleset, RulesetAttr, RulesetCreatedAttr,
        Scope, ABI,
    };
    let abi = ABI::V10;
    let readable = AccessFs::from_read(abi) & !AccessFs::Execute;
    let mut ruleset = Ruleset::default()
        .handle_access(AccessFs::from_all(abi))?
        .handle_access(AccessNet::from_all(abi))?
        .scope(Scope::from_all(abi))?
        .create()?;
    for p in read {
        // A folder on the import path that does not exist is nothing to allow.
        let Ok(fd) = PathFd::new(p) else { continue };
        let access = if Path::new(p).is_dir() {
            readable
        } else {
            readable & AccessFs::from_file(abi)
        };
        ruleset = ruleset.add_rule(PathBeneath::new(fd, access))?;
    }
    Ok(ruleset.restrict_self()?.ruleset)
}

type Filter = seccompiler::BpfProgram;

fn apply(f: &Filter) -> Result<(), SandboxError> {
    Ok(seccompiler::apply_filter(f)?)
}

fn arch() -> Result<seccompiler::TargetArch, SandboxError> {
    Ok(std::env::consts::ARCH.try_into()?)
}

/// The system calls no robot may make, before its box or in it, each answered with
/// `EPERM` (sockets, tracing, mounts, namespaces…); and `clone3` with
/// `ENOSYS`, so that the C library starts threads (and a fork server its robots) with
/// `clone`, whose flags a filter can read.
fn shared_filters() -> Result<(Filter, Filter), SandboxError> {
    use seccompiler::{SeccompAction, SeccompFilter};
    let denied = [
        libc::SYS_socket,
        libc::SYS_socketpair,
        libc::SYS_ptrace,
        libc::SYS_process_vm_readv,
        libc::SYS_process_vm_writev,
        libc::SYS_mount,
        libc::SYS_umount2,
        libc::SYS_pivot_root,
        libc::SYS_chroot,
        libc::SYS_unshare,
        libc::SYS_setns,
        libc::SYS_open_by_handle_at,
        libc::SYS_name_to_handle_at,
        libc::SYS_io_uring_setup,
        libc::SYS_init_module,
        libc::SYS_finit_module,
        libc::SYS_delete_module,
        libc::SYS_kexec_load,
        libc::SYS_bpf,
        libc::SYS_perf_event_open,
        libc::SYS_userfaultfd,
        libc::SYS_keyctl,
        libc::SYS_add_key,
        libc::SYS_request_key,
        libc::SYS_reboot,
        libc::SYS_swapon,
        libc::SYS_swapoff,
    ]
    .into_iter()
    .map(|s| (s, vec![]))
    .collect();
    let eperm = SeccompAction::Errno(libc::EPERM as u32);
    let deny = SeccompFilter::new(denied, SeccompAction::Allow, eperm, arch()?)?.try_into()?;
    let clone3 = SeccompFilter::new(
        [(libc::SYS_clone3, vec![])].into_iter().collect(),
        SeccompAction::Allow,
        SeccompAction::Errno(libc::ENOSYS as u32),
        arch()?,
    )?
    .try_into()?;
    Ok((deny, clone3))
}

/// What a robot does before its box and never after, each answered with `EPERM`: no
/// truncation of any file (iceoryx2 sizes the segments a robot creates with it; the
/// doorbell and the segments it holds are `MAP_SHARED`, and truncating one would be a
/// SIGBUS in the medium), and no new process — `execve`, `fork`, `vfork`, a `clone`
/// that is not a thread of this process — unless the scenario allows robot processes.
/// Each robot installs it itself (a fork server must fork).
fn own_filter(processes: bool) -> Result<Filter, SandboxError> {
    use seccompiler::{
        SeccompAction, SeccompCmpArgLen, SeccompCmpOp, SeccompCondition, SeccompFilter, SeccompRule,
    };
    use std::collections::BTreeMap;
    let mut denied: BTreeMap<i64, Vec<SeccompRule>> =
        [libc::SYS_ftruncate, libc::SYS_truncate, libc::SYS_fallocate]
            .into_iter()
            .map(|s| (s, vec![]))
            .collect();
    if !processes {
        for s in [libc::SYS_execve, libc::SYS_execveat] {
            denied.insert(s, vec![]);
        }
        #[cfg(target_arch = "x86_64")]
        for s in [libc::SYS_fork, libc::SYS_vfork] {
            denied.insert(s, vec![]);
        }
        let not_a_thread = SeccompCondition::new(
            0,
            SeccompCmpArgLen::Qword,
            SeccompCmpOp::MaskedEq(libc::CLONE_THREAD as u64),
            0,
        )?;
        denied.insert(libc::SYS_clone, vec![SeccompRule::new(vec![not_a_thread])?]);
    }
    let eperm = SeccompAction::Errno(libc::EPERM as u32);
    Ok(SeccompFilter::new(denied, SeccompAction::Allow, eperm, arch()?)?.try_into()?)
}
