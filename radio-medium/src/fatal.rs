//! A last word before a fatal memory fault, for the processes that map a run's shared
//! memory (the medium and the supervisor's snapshot relay).
//!
//! Any local process of the same user can truncate or overwrite a run's files in
//! `/dev/shm`. A truncated segment faults with SIGBUS on the next access, and random
//! bytes over iceoryx2's bookkeeping can send it through a wild pointer (SIGSEGV). Neither
//! can be recovered from inside the process that mapped the memory, so this only says
//! what happened on stderr (with `write(2)`, the one thing a signal handler may do) and
//! then lets the signal end the process as it would have: the handler is reset on entry
//! (`SA_RESETHAND`), so the faulting access runs again and the default action follows.
//! The parent sees the real signal in the exit status.

use nix::libc;
use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet, Signal};
use std::sync::OnceLock;

static WHO: OnceLock<&'static str> = OnceLock::new();

/// From now on a SIGBUS or SIGSEGV prints `<who>: fatal <signal> at <address> ...` on
/// stderr before it ends the process.
pub fn announce_fatal_faults(who: &'static str) {
    let _ = WHO.set(who);
    let action = SigAction::new(
        SigHandler::SigAction(on_fault),
        SaFlags::SA_SIGINFO | SaFlags::SA_RESETHAND | SaFlags::SA_ONSTACK,
        SigSet::empty(),
    );
    for sig in [Signal::SIGBUS, Signal::SIGSEGV] {
        // SAFETY: the handler only formats into a stack buffer and calls write(2).
        if let Err(e) = unsafe { sigaction(sig, &action) } {
            eprintln!("{who}: cannot install the {sig} handler: {e}");
        }
    }
}

extern "C" fn on_fault(sig: libc::c_int, info: *mut libc::siginfo_t, _: *mut libc::c_void) {
    let mut buf = [0u8; 320];
    let mut n = 0;
    let mut put = |s: &[u8]| {
        let k = s.len().min(buf.len() - n);
        buf[n..n + k].copy_from_slice(&s[..k]);
        n += k;
    };
    put(WHO.get().copied().unwrap_or("process").as_bytes());
    put(if sig == libc::SIGBUS {
        b": fatal SIGBUS at 0x"
    } else {
        b": fatal SIGSEGV at 0x"
    });
    // SAFETY: the kernel passes a valid siginfo to an SA_SIGINFO handler.
    let addr = if info.is_null() {
        0
    } else {
        unsafe { (*info).si_addr() as usize }
    };
    let mut hex = [0u8; 16];
    for (i, h) in hex.iter_mut().enumerate() {
        *h = b"0123456789abcdef"[(addr >> (60 - 4 * i)) & 0xf];
    }
    put(&hex);
    put(if sig == libc::SIGBUS {
        b": a shared-memory file of the run was truncated (another process shrank a file in /dev/shm)\n"
    } else {
        b": memory of the run was damaged (random bytes over a file in /dev/shm?)\n"
    });
    // SAFETY: write(2) is async-signal-safe; the buffer is ours.
    unsafe {
        libc::write(2, buf.as_ptr().cast(), n);
    }
}
