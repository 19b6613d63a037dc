//! What a supervisor run or the bench itself left on the machine: processes, zombies and
//! iceoryx2 or doorbell files. Found ones are reported, and removed where the bench can.

use super::common::signal;
use super::report::Report;
use nix::sys::signal::Signal;
use shared::ipc;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Live processes started by supervisor `pid` (they carry `--parent-pid <pid>`).
pub fn children_of_run(pid: u32) -> Vec<(u32, String)> {
    let mut out = vec![];
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    let want = pid.to_string();
    for e in entries.flatten() {
        let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(format!("/proc/{p}/cmdline")) else {
            continue;
        };
        let args: Vec<String> = cmd
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        if args
            .windows(2)
            .any(|w| w[0] == "--parent-pid" && w[1] == want)
        {
            let mut name = Path::new(&args[0])
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            // A forked robot carries its fork server's command line and names itself
            // `robot-<id>`; the server does not.
            let comm = std::fs::read_to_string(format!("/proc/{p}/comm")).unwrap_or_default();
            let forked = comm
                .trim_end()
                .strip_prefix("robot-")
                .is_some_and(|id| id.parse::<u32>().is_ok());
            if args.iter().any(|a| a == "--fork-server") && !forked {
                name = "fork-server".into();
            }
            out.push((p, name));
        }
    }
    out
}

/// Every file under /dev/shm and /tmp/iceoryx2 whose name starts with `stem`.
fn files_with_stem(stem: &str) -> Vec<PathBuf> {
    radio_medium::cleanup::files_with_prefix(&radio_medium::cleanup::iceoryx2_dirs(), stem)
}

/// The iceoryx2 files of the runs of process `pid` (the bench's own, or a supervisor's).
fn files_of(pid: u32) -> Vec<PathBuf> {
    files_with_stem(&format!("{}{pid}_", ipc::PREFIX_STEM))
}

/// After supervisor `pid` exited: no process and no iceoryx2 file of its run may be left.
pub fn check_run(pid: u32, report: &mut Report) {
    // The supervisor reaps its children before it exits; give the kernel a moment.
    let start = Instant::now();
    while !children_of_run(pid).is_empty() && start.elapsed() < Duration::from_secs(3) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = children_of_run(pid);
    if !left.is_empty() {
        report.leftovers.push(format!(
            "supervisor {pid} left {} processes: {:?}",
            left.len(),
            left.iter().take(5).collect::<Vec<_>>()
        ));
        for (p, _) in left {
            signal(p, Signal::SIGKILL);
        }
    }
    note_files(report, &files_of(pid), |k| {
        format!("supervisor {pid} left {k} iceoryx2 files")
    });
}

/// Records `files` as left behind, if there are any: `what(how many)`, then the first.
/// True if there were any.
fn note_files(report: &mut Report, files: &[PathBuf], what: impl FnOnce(usize) -> String) -> bool {
    let Some(first) = files.first() else {
        return false;
    };
    report
        .leftovers
        .push(format!("{}, e.g. {}", what(files.len()), first.display()));
    true
}

/// At the end: no child of the bench (zombies included), no file of the bench's own
/// prefixes, nothing of any supervisor run it started.
pub fn check_bench(report: &mut Report) {
    let me = std::process::id();
    // Children of this process that are still there (zombies included).
    let mut kids = vec![];
    if let Ok(entries) = std::fs::read_dir("/proc") {
        for e in entries.flatten() {
            let Some(p) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
                continue;
            };
            let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r.trim().to_string()) else {
                continue;
            };
            let f: Vec<&str> = rest.split_whitespace().collect();
            if f.len() > 1 && f[1] == me.to_string() {
                kids.push(format!("{p} ({})", f[0]));
            }
        }
    }
    if !kids.is_empty() {
        report.leftovers.push(format!(
            "children of the bench still present: {}",
            kids.join(", ")
        ));
    }
    if note_files(report, &files_of(me), |k| {
        format!("{k} iceoryx2 files of the bench")
    }) {
        for p in &report.prefixes {
            radio_medium::cleanup::remove_run_files(p);
        }
    }
    for &pid in &report.supervisor_pids.clone() {
        note_files(report, &files_of(pid), |k| {
            format!("{k} iceoryx2 files of supervisor {pid}")
        });
        let c = children_of_run(pid);
        if !c.is_empty() {
            report
                .leftovers
                .push(format!("{} processes of supervisor {pid}", c.len()));
        }
    }
}
