//! Identity and isolation: a rogue cannot join a run, and runs never meet.

use crate::common::*;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use shared::wire::{Action, Frame, RobotTruth, SnapshotHeader};
use std::time::Duration;

/// The iceoryx2 prefix of the run of supervisor `pid`, from its files.
fn prefix_of(pid: u32) -> Option<String> {
    run_files(pid).iter().find_map(|p| {
        let name = p.file_name()?.to_string_lossy().into_owned();
        let mut parts = name.splitn(4, '_');
        let (a, b, c) = (parts.next()?, parts.next()?, parts.next()?);
        Some(format!("{a}_{b}_{c}_"))
    })
}

/// Tries to speak in the run with `prefix` every way a robot or the medium could.
/// Returns what it managed to do.
fn rogue_attempts(prefix: &str) -> Vec<String> {
    let config = shared::ipc::config(prefix).unwrap();
    let node = NodeBuilder::new()
        .config(&config)
        .create::<ipc::Service>()
        .unwrap();
    let mut got_in = vec![];
    let name = |s: &str| -> ServiceName { s.try_into().unwrap() };
    for id in [0u32, 3] {
        let a = name(&shared::ipc::action_service(id, 0));
        if let Ok(svc) = node
            .service_builder(&a)
            .publish_subscribe::<Action>()
            .open()
        {
            if let Ok(p) = svc.publisher_builder().create() {
                let mut bad = Action::new(id + 1, 0, f64::NAN, shared::wire::RobotState::Forward);
                bad.broadcast.len = 10_000;
                let _ = p.send_copy(bad);
                got_in.push(format!("published on {a}"));
            }
        }
        if let Ok(svc) = node.service_builder(&a).event().open() {
            if svc.notifier_builder().create().is_ok() {
                got_in.push(format!("notifier on {a}"));
            }
        }
        let f = name(&shared::ipc::frame_service(id, 0));
        if let Ok(svc) = node.service_builder(&f).publish_subscribe::<Frame>().open() {
            if svc.publisher_builder().create().is_ok() {
                got_in.push(format!("publisher on {f}"));
            }
            if svc.subscriber_builder().create().is_ok() {
                got_in.push(format!("subscriber on {f}"));
            }
        }
    }
    // With port workers: the medium's and the workers' own services.
    use radio_medium::process::ports::{
        port_action_service, port_frame_service, world, Forwarded, PortFrame,
    };
    let pf = name(&port_frame_service(0));
    if let Ok(svc) = node
        .service_builder(&pf)
        .publish_subscribe::<Frame>()
        .user_header::<PortFrame>()
        .open()
    {
        if svc.publisher_builder().create().is_ok() {
            got_in.push(format!("publisher on {pf}"));
        }
        if svc.subscriber_builder().create().is_ok() {
            got_in.push(format!("subscriber on {pf}"));
        }
    }
    let pa = name(&port_action_service(0));
    if let Ok(svc) = node
        .service_builder(&pa)
        .publish_subscribe::<Action>()
        .user_header::<Forwarded>()
        .open()
    {
        if svc.publisher_builder().create().is_ok() {
            got_in.push(format!("publisher on {pa}"));
        }
        if svc.subscriber_builder().create().is_ok() {
            got_in.push(format!("subscriber on {pa}"));
        }
    }
    // The world the medium hands its sensing workers: every robot's truth.
    let w = name(world::SERVICE);
    if let Ok(svc) = node
        .service_builder(&w)
        .publish_subscribe::<[world::Entry]>()
        .user_header::<world::Header>()
        .open()
    {
        if svc
            .publisher_builder()
            .initial_max_slice_len(64)
            .create()
            .is_ok()
        {
            got_in.push(format!("publisher on {w}"));
        }
        if svc.subscriber_builder().create().is_ok() {
            got_in.push(format!("subscriber on {w}"));
        }
    }
    let s = name(shared::ipc::SNAPSHOT_SERVICE);
    if let Ok(svc) = node
        .service_builder(&s)
        .publish_subscribe::<[RobotTruth]>()
        .user_header::<SnapshotHeader>()
        .open()
    {
        if svc
            .publisher_builder()
            .initial_max_slice_len(64)
            .create()
            .is_ok()
        {
            got_in.push("publisher on snapshot".into());
        }
    }
    let k = name(shared::ipc::ACK_SERVICE);
    if let Ok(svc) = node.service_builder(&k).publish_subscribe::<u64>().open() {
        if let Ok(p) = svc.publisher_builder().create() {
            let _ = p.send_copy(u64::MAX);
            got_in.push("publisher on snapshot-ack".into());
        }
    }
    got_in
}

/// Runs `args` over iceoryx2 while `intrude(prefix, metrics.csv)` acts on it (once ten
/// rows are written), then the same run in-process and alone; asserts the poses are
/// equal and returns the two run folders.
fn run_with_intruder(
    dir: &std::path::Path,
    args: &[&str],
    intrude: impl FnOnce(&str, &std::path::Path),
) -> (std::path::PathBuf, std::path::PathBuf) {
    let out = dir.join("with-rogue");
    let mut a: Vec<&str> = args.to_vec();
    a.extend(["--out", out.to_str().unwrap()]);
    let mut sup = Running::start(&a);
    let metrics = out.join("metrics.csv");
    sup.wait_for_rows(10);
    let prefix = prefix_of(sup.pid()).expect("the run's prefix");
    intrude(&prefix, &metrics);
    assert!(sup.wait().success());
    let alone = dir.join("alone");
    let mut b: Vec<&str> = args.to_vec();
    b.extend(["--transport", "inproc", "--out", alone.to_str().unwrap()]);
    assert!(run(&b).status.success());
    assert!(
        std::fs::read(out.join("poses.csv")).unwrap()
            == std::fs::read(alone.join("poses.csv")).unwrap(),
        "the rogue changed the run"
    );
    (out, alone)
}

#[test]
fn a_rogue_process_is_refused_by_every_service_and_the_run_is_unchanged() {
    let dir = scratch("rogue");
    let args = [
        "run",
        "--robots",
        "20",
        "--steps",
        "300",
        "--seed",
        "21",
        "--tick-period-ms",
        "5",
        "--poses",
    ];
    let (out, _) = run_with_intruder(&dir, &args, rogue_in_every_service);
    assert_eq!(summary(&out)["invalid_samples"]["action"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn with_port_workers_a_rogue_is_refused_by_every_service_and_the_run_is_unchanged() {
    let dir = scratch("rogue-ports");
    let args = [
        "run",
        "--robots",
        "70",
        "--robots-per-port-worker",
        "64",
        "--steps",
        "300",
        "--seed",
        "22",
        "--tick-period-ms",
        "5",
        "--poses",
    ];
    let (out, _) = run_with_intruder(&dir, &args, |prefix, metrics| {
        // The workers' services exist, so the attempts on them below mean something.
        let config = shared::ipc::config(prefix).unwrap();
        let names = [0, 1]
            .map(radio_medium::process::ports::port_frame_service)
            .into_iter()
            .chain([radio_medium::process::ports::world::SERVICE.to_string()]);
        for name in names {
            let pf: ServiceName = name.as_str().try_into().unwrap();
            let exists = <ipc::Service as iceoryx2::service::Service>::does_exist(
                &pf,
                &config,
                iceoryx2::service::messaging_pattern::MessagingPattern::PublishSubscribe,
            );
            assert!(matches!(exists, Ok(true)), "{pf}: {exists:?}");
        }
        rogue_in_every_service(prefix, metrics);
    });
    assert_eq!(summary(&out)["invalid_samples"]["action"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The names and states of the nodes of the run with `prefix`, as iceoryx2 lists them.
fn node_states(prefix: &str) -> Vec<(String, &'static str)> {
    let config = shared::ipc::config(prefix).unwrap();
    let mut nodes = vec![];
    let _ = Node::<ipc::Service>::list(&config, |state| {
        let (name, what) = match &state {
            NodeState::Alive(v) => (v.details().as_ref().map(|d| d.name().to_string()), "alive"),
            NodeState::Dead(v) => (v.details().as_ref().map(|d| d.name().to_string()), "dead"),
            NodeState::Inaccessible(_) => (None, "inaccessible"),
            NodeState::Undefined(_) => (None, "undefined"),
        };
        nodes.push((name.unwrap_or_default(), what));
        CallbackProgression::Continue
    });
    nodes
}

#[test]
fn after_a_robot_dies_and_its_node_is_cleaned_up_the_medium_still_holds_every_port() {
    // The medium removes a dead robot's node with iceoryx2's dead-node cleanup, which
    // removes every node that looks dead: the medium's own node must look alive, or its
    // ports are freed for anyone to take.
    let dir = scratch("rogue-after-death");
    let out = dir.join("r");
    let mut sup = Running::start(&[
        "run",
        "--robots",
        "8",
        "--steps",
        "100000",
        "--tick-period-ms",
        "5",
        "--kill",
        "5@3",
        "--out",
        out.to_str().unwrap(),
    ]);
    sup.wait_for_rows(10);
    let prefix = prefix_of(sup.pid()).expect("the run's prefix");
    let robot5 = shared::ipc::robot_node_name(5);
    eventually(
        "the killed robot's node is cleaned up",
        Duration::from_secs(60),
        || !node_states(&prefix).iter().any(|(n, _)| *n == robot5),
    );
    let nodes = node_states(&prefix);
    assert!(
        nodes.iter().any(|(n, _)| n == shared::ipc::MEDIUM_NODE),
        "the medium's node is listed: {nodes:?}"
    );
    let not_alive: Vec<_> = nodes.iter().filter(|(_, s)| *s != "alive").collect();
    assert!(not_alive.is_empty(), "nodes that look dead: {not_alive:?}");
    let got_in = rogue_attempts(&prefix);
    assert!(got_in.is_empty(), "the rogue got in: {got_in:?}");
    sup.stop(nix::sys::signal::Signal::SIGTERM);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The rogue of the test above: it finds the run, may listen, cannot speak.
fn rogue_in_every_service(prefix: &str, metrics: &std::path::Path) {
    // The rogue really found the run: it may listen to the truth (one spare slot, for a
    // viewer), it just cannot speak.
    {
        let config = shared::ipc::config(prefix).unwrap();
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .unwrap();
        let s: ServiceName = shared::ipc::SNAPSHOT_SERVICE.try_into().unwrap();
        let svc = node
            .service_builder(&s)
            .publish_subscribe::<[RobotTruth]>()
            .user_header::<SnapshotHeader>()
            .open()
            .expect("the rogue finds the run's snapshot service");
        assert!(svc.subscriber_builder().create().is_ok());
    }
    let got_in = rogue_attempts(prefix);
    assert!(got_in.is_empty(), "the rogue got in: {got_in:?}");
    assert!(
        rows_so_far(metrics) < 300,
        "the rogue tried while the run went on"
    );
}

#[test]
fn a_rogue_ringing_the_doorbell_costs_time_never_a_decision() {
    let dir = scratch("rogue-bell");
    let args = [
        "run",
        "--robots",
        "12",
        "--steps",
        "150",
        "--seed",
        "8",
        "--poses",
        "--tick-period-ms",
        "2",
    ];
    let mut rounds = 0u64;
    let (out, _) = run_with_intruder(&dir, &args, |prefix, metrics| {
        let bell = shared::doorbell::Doorbell::open(prefix, 12).expect("the doorbell");
        // Same user, so it can write every word: false posts for every robot (and ids
        // past the fleet), rounds that never complete or complete at once, every ring.
        while rows_so_far(metrics) < 151 && rounds < 2_000_000 {
            bell.expect(if rounds.is_multiple_of(2) {
                u32::MAX
            } else {
                0
            });
            for id in 0..20 {
                bell.post(id);
            }
            bell.ring_everyone();
            bell.ring_robot((rounds % 12) as u32);
            bell.ring_medium();
            rounds += 1;
        }
    });
    assert!(
        rounds > 100,
        "the rogue rang while the run went on ({rounds} rounds)"
    );
    assert_eq!(summary(&out)["deadline_misses"], 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_concurrent_runs_with_the_same_seed_give_what_each_gives_alone() {
    let dir = scratch("concurrent");
    let args = |out: &std::path::Path| -> Vec<String> {
        [
            "run",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "5",
            "--poses",
            "--out",
            out.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("alone"));
    let aa = args(&a);
    let bb = args(&b);
    let mut ra = Running::start(&aa.iter().map(String::as_str).collect::<Vec<_>>());
    let mut rb = Running::start(&bb.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(ra.wait().success() && rb.wait().success());
    let cc = args(&c);
    assert!(run(&cc.iter().map(String::as_str).collect::<Vec<_>>())
        .status
        .success());
    let pa = std::fs::read(a.join("poses.csv")).unwrap();
    assert!(
        pa == std::fs::read(b.join("poses.csv")).unwrap(),
        "concurrent runs differ"
    );
    assert!(
        pa == std::fs::read(c.join("poses.csv")).unwrap(),
        "a concurrent run differs from the same run alone"
    );
    for d in [&a, &b, &c] {
        assert_eq!(summary(d)["deadline_misses"], 0);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
