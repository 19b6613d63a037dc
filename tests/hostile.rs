//! A hostile machine: what another local process can do to a run's files, a robot binary
//! that cannot start, other users, and limits. The supervisor must survive all of it,
//! say what happened and leave nothing behind.

use crate::common::*;
use nix::sys::signal::Signal;
use std::path::{Path, PathBuf};

/// The snapshot service's connection segment (medium → the supervisor's subscriber) and
/// the medium's snapshot data segment, of supervisor `pid`'s run.
fn snapshot_segments(pid: u32) -> (PathBuf, PathBuf) {
    let stem = format!("swarm_{pid}_");
    let nodes = Path::new(shared::ipc::ROOT_PATH).join("nodes");
    let mut ports = vec![];
    for dir in std::fs::read_dir(&nodes).unwrap().flatten() {
        let files: Vec<PathBuf> = std::fs::read_dir(dir.path())
            .map(|r| r.flatten().map(|e| e.path()).collect())
            .unwrap_or_default();
        let ours = files.iter().any(|f| {
            let name = f.file_name().unwrap().to_string_lossy();
            name.starts_with(&stem)
                && name.ends_with("node.details")
                && std::fs::read_to_string(f).is_ok_and(|t| t.contains("name = \"supervisor\""))
        });
        if ours {
            ports.extend(files.iter().filter_map(|f| {
                let name = f.file_name()?.to_string_lossy().into_owned();
                let id = name.strip_suffix(".port_tag")?.rsplit('_').next()?;
                Some(id.to_string())
            }));
        }
    }
    let shm: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.file_name().unwrap().to_string_lossy().starts_with(&stem))
        .collect();
    let connection = shm
        .iter()
        .find(|p| {
            let name = p.file_name().unwrap().to_string_lossy();
            name.ends_with(".connection")
                && ports
                    .iter()
                    .any(|id| name.ends_with(&format!("_{id}.connection")))
        })
        .expect("the snapshot connection segment")
        .clone();
    let name = connection
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    let publisher = name.split('_').nth(4).unwrap().to_string();
    let data = shm
        .iter()
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .ends_with(&format!("_{publisher}.data"))
        })
        .expect("the snapshot data segment")
        .clone();
    (connection, data)
}

fn overwrite_start_with_random_bytes(path: &Path) {
    use std::io::{Read, Write};
    let mut bytes = [0u8; 4096];
    std::fs::File::open("/dev/urandom")
        .unwrap()
        .read_exact(&mut bytes)
        .unwrap();
    let len = std::fs::metadata(path).unwrap().len().min(4096) as usize;
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .unwrap()
        .write_all(&bytes[..len])
        .unwrap();
}

fn truncate(path: &Path) {
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .unwrap()
        .set_len(0)
        .unwrap();
}

/// Starts a run, lets it record some ticks, damages its files with `damage` (given the
/// supervisor's pid) and checks that the supervisor ends it in order: exit 1, a summary
/// with one of `reasons`, one metrics row per recorded tick, nothing left. Returns the
/// summary.
fn damage_a_run(name: &str, reasons: &[&str], damage: impl FnOnce(u32)) -> serde_json::Value {
    let dir = scratch(name);
    let out = dir.join("r");
    let mut sup = Running::long_run(3, &["--tick-period-ms", "5"], &out);
    sup.wait_for_rows(10);
    damage(sup.pid());
    let status = sup.wait();
    assert_eq!(
        status.code(),
        Some(1),
        "{name}: the supervisor itself survives"
    );
    let s = summary(&out);
    assert!(
        reasons.contains(&s["reason"].as_str().unwrap()),
        "{name}: reason {} ({})",
        s["reason"],
        s["detail"]
    );
    assert_one_row_per_tick(&out, s["ticks_recorded"].as_u64().unwrap() as usize);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
    s
}

#[test]
fn random_bytes_over_the_snapshot_connection_end_the_run_with_a_summary_and_nothing_left() {
    // With the medium stopped, only the supervisor's side reads the damaged segment.
    let s = damage_a_run("conn-random", &["shared-memory-damaged"], |pid| {
        signal_pid(medium_pid(pid).unwrap(), Signal::SIGSTOP);
        overwrite_start_with_random_bytes(&snapshot_segments(pid).0);
    });
    assert!(s["detail"].as_str().unwrap().contains("/dev/shm"));
}

#[test]
fn a_truncated_snapshot_connection_ends_the_run_with_a_summary_and_nothing_left() {
    let s = damage_a_run("conn-trunc", &["shared-memory-damaged"], |pid| {
        signal_pid(medium_pid(pid).unwrap(), Signal::SIGSTOP);
        truncate(&snapshot_segments(pid).0);
    });
    assert!(s["detail"].as_str().unwrap().contains("SIGBUS"));
}

#[test]
fn random_bytes_over_a_running_runs_snapshot_connection_do_not_crash_the_supervisor() {
    // Medium and relay both read it: whichever falls first ends the run.
    damage_a_run(
        "conn-random-live",
        &["shared-memory-damaged", "medium-died"],
        |pid| overwrite_start_with_random_bytes(&snapshot_segments(pid).0),
    );
}

#[test]
fn a_truncated_snapshot_data_segment_does_not_crash_the_supervisor() {
    damage_a_run(
        "data-trunc",
        &["shared-memory-damaged", "medium-died"],
        |pid| truncate(&snapshot_segments(pid).1),
    );
}

#[test]
fn a_truncated_doorbell_does_not_crash_the_supervisor() {
    damage_a_run(
        "bell-trunc",
        &["shared-memory-damaged", "medium-died"],
        |pid| {
            let bell = std::fs::read_dir("/dev/shm")
                .unwrap()
                .flatten()
                .map(|e| e.path())
                .find(|p| {
                    let n = p.file_name().unwrap().to_string_lossy();
                    n.starts_with(&format!("swarm_{pid}_")) && n.ends_with("doorbell")
                })
                .expect("the doorbell");
            truncate(&bell);
        },
    );
}

#[test]
fn random_bytes_over_the_mediums_data_segments_end_the_run_with_a_summary() {
    damage_a_run(
        "medium-data-random",
        &["shared-memory-damaged", "medium-died"],
        |pid| {
            let stem = format!("swarm_{pid}_");
            for p in std::fs::read_dir("/dev/shm")
                .unwrap()
                .flatten()
                .map(|e| e.path())
            {
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                if n.starts_with(&stem) && n.ends_with(".data") {
                    overwrite_start_with_random_bytes(&p);
                }
            }
        },
    );
}

#[test]
fn a_respawn_that_never_says_hello_is_a_death_and_counts_against_the_restart_limit() {
    use std::os::unix::fs::PermissionsExt;
    let dir = scratch("respawn-fails");
    let bins = dir.join("bin");
    std::fs::create_dir_all(&bins).unwrap();
    std::os::unix::fs::symlink(bin_dir().join("radio-medium"), bins.join("radio-medium")).unwrap();
    // The first fleet starts for real; once `broken` exists every start exits at once.
    let broken = dir.join("broken");
    let agent = bins.join("robot-agent");
    std::fs::write(
        &agent,
        format!(
            "#!/bin/sh\n[ -e '{}' ] && exit 0\nexec '{}' \"$@\"\n",
            broken.display(),
            bin_dir().join("robot-agent").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&agent, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = dir.join("r");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "4",
        "--steps",
        "150",
        "--tick-period-ms",
        "10",
        "--kill",
        "3@40",
        "--respawn-after",
        "10",
        "--max-restarts",
        "2",
        // The script above stands between the supervisor and each exec; a forked robot
        // never passes through it.
        "--spawn",
        "exec",
        "--bin-dir",
        bins.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    sup.wait_for_fleet(4);
    std::fs::write(&broken, b"").unwrap();
    assert!(sup.wait().success());
    let events = csv_rows(&out.join("events.csv"));
    let seen: Vec<(&str, &str, &str)> = events.iter().map(|e| (&e[2], &e[3], &e[4])).collect();
    assert_eq!(
        seen,
        [
            ("3", "kill", "schedule"),
            ("3", "death", "schedule"),
            ("3", "respawn", "restart-policy"),
            ("3", "death", "respawn-failed"),
            ("3", "respawn", "restart-policy"),
            ("3", "death", "respawn-failed"),
            ("3", "restart-limit", "2 restarts within 1000 ticks"),
        ]
    );
    let ticks: Vec<u64> = events.iter().map(|e| e[0].parse().unwrap()).collect();
    assert_eq!(
        ticks[2],
        ticks[1] + 10,
        "respawned --respawn-after ticks after"
    );
    let alive = csv_rows(&out.join("metrics.csv"));
    assert_eq!(&alive.last().unwrap()[1], "3", "it stays dead");
    assert_eq!(summary(&out)["events"]["death"], 3);
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn no_file_of_a_run_is_writable_by_another_user() {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    use std::os::unix::process::CommandExt;
    let dir = scratch("private-files");
    let out = dir.join("r");
    let mut sup = Running::long_run(3, &[], &out);
    sup.wait_for_rows(5);
    let files = run_files(sup.pid());
    assert!(files.len() > 10, "a run has files: {files:?}");
    let open: Vec<String> = files
        .iter()
        .filter_map(|f| {
            let m = std::fs::symlink_metadata(f).ok()?;
            (m.permissions().mode() & 0o022 != 0).then(|| format!("{} {:o}", f.display(), m.mode()))
        })
        .collect();
    assert!(open.is_empty(), "group- or world-writable: {open:?}");
    if std::fs::metadata("/proc/self").unwrap().uid() == 0 {
        // As user `nobody`, try to open each file for writing (no create, no truncate).
        let o = std::process::Command::new("/bin/sh")
            .arg("-c")
            .arg(r#"for f in "$@"; do dd of="$f" conv=notrunc,nocreat count=0 status=none 2>/dev/null </dev/null && echo "$f"; done; true"#)
            .arg("sh")
            .args(&files)
            .uid(65534)
            .gid(65534)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let written = String::from_utf8_lossy(&o.stdout);
        assert!(written.trim().is_empty(), "nobody could write: {written}");
    } else {
        panic!("not root: the check as another user needs root (CI runs as root)");
    }
    assert_eq!(sup.stop(Signal::SIGTERM).code(), Some(130));
    assert_nothing_left(sup.pid());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_fleet_past_the_file_limit_is_refused_before_anything_starts() {
    use std::os::unix::process::CommandExt;
    let dir = scratch("fd-limit");
    let out = dir.join("r");
    // The machine's hard limit may be anything: give the supervisor one of 5,000.
    let mut c = supervisor();
    c.args(["run", "--robots", "600", "--out", out.to_str().unwrap()]);
    // SAFETY: setrlimit only, between fork and exec.
    unsafe {
        c.pre_exec(|| {
            nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE, 1024, 5000)
                .map_err(std::io::Error::from)
        });
    }
    let o = c.output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("6124 open files") && err.contains("hard limit is 5000"),
        "{err}"
    );
    assert!(err.contains("at most 487 robots"), "{err}");
    assert!(!out.exists(), "nothing is written");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_stale_run_sweep_keeps_a_run_whose_owner_lock_is_held_whatever_its_pid() {
    use rustix::fs::{flock, FlockOperation};
    // Runs started in another pid namespace (/dev/shm shared): their pid means nothing
    // here. 4,000,000 is above this machine's pid_max.
    let shm = Path::new("/dev/shm");
    let nonce = std::process::id();
    let [live, dead, legacy] =
        [1, 2, 3].map(|k| format!("swarm_4000000_{:04x}{k:04x}_", nonce & 0xffff));
    for p in [&live, &dead, &legacy] {
        std::fs::write(shm.join(format!("{p}segment.data")), b"x").unwrap();
    }
    let held = std::fs::File::create(shm.join(format!("{live}owner"))).unwrap();
    flock(&held, FlockOperation::LockShared).unwrap();
    std::fs::File::create(shm.join(format!("{dead}owner"))).unwrap();

    // Every iceoryx2 run sweeps when it starts.
    let dir = scratch("sweep-lock");
    let o = run(&[
        "run",
        "--robots",
        "2",
        "--steps",
        "3",
        "--out",
        dir.join("r").to_str().unwrap(),
    ]);
    let left = |p: &str| shm.join(format!("{p}segment.data")).exists();
    let (kept, swept, legacy_swept) = (left(&live), !left(&dead), !left(&legacy));
    let dead_owner_swept = !shm.join(format!("{dead}owner")).exists();
    for p in [&live, &dead, &legacy] {
        for f in ["segment.data", "owner"] {
            let _ = std::fs::remove_file(shm.join(format!("{p}{f}")));
        }
    }
    assert!(o.status.success());
    assert!(kept, "a run whose owner holds its lock is kept");
    assert!(swept && dead_owner_swept, "a run nobody holds is swept");
    assert!(legacy_swept, "a run without a lock file goes by its pid");
    let _ = std::fs::remove_dir_all(&dir);
}
