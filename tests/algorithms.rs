//! Every controller, and the matrix model, agree across transports bit for bit.

use crate::common::*;

#[test]
fn each_continuous_controller_gives_identical_poses_in_processes_and_in_process() {
    let dir = scratch("algorithms");
    for (k, args) in [
        vec![
            "--algorithm",
            "alpha-continuous",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "3",
        ],
        vec![
            "--algorithm",
            "beta",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "4",
            "--collision-avoidance",
            "off",
        ],
        vec![
            "--algorithm",
            "improved",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "5",
            "--alpha",
            "2",
        ],
        vec![
            "--algorithm",
            "improved",
            "--robots",
            "12",
            "--steps",
            "200",
            "--seed",
            "6",
            "--noise",
            "thesis:25",
            "--control",
            "45@120",
        ],
        // The first reading of §5.3, kept as options.
        vec![
            "--algorithm",
            "improved",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "7",
            "--follow-heading",
            "bom",
            "--follow-timing",
            "signal",
            "--follow-priority",
            "pair",
            "--lone-turn",
            "uturn",
        ],
        // The robust variant: per-neighbour tracks, held broadcasts and avoidance state
        // are robot-local, so they too must not depend on the transport.
        vec![
            "--algorithm",
            "improved",
            "--robots",
            "20",
            "--steps",
            "200",
            "--seed",
            "8",
            "--variant",
            "robust",
            "--noise",
            "gaussian:0.1",
        ],
    ]
    .iter()
    .enumerate()
    {
        let a = poses_of_run(args, "iceoryx2", &dir.join(format!("{k}-ipc")));
        let b = poses_of_run(args, "inproc", &dir.join(format!("{k}-inproc")));
        assert!(a == b, "poses differ between transports for {args:?}");
        let states = String::from_utf8_lossy(&a);
        assert!(
            states.contains("coherence") || states.contains("bridge"),
            "{args:?}: the rules never fired, so the test would prove little"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn matrix_model_robots_in_process_and_robot_processes_agree_on_grid_alpha() {
    let dir = scratch("matrix");
    for (k, args) in [
        vec![
            "--algorithm",
            "alpha",
            "--robots",
            "20",
            "--steps",
            "300",
            "--seed",
            "11",
        ],
        vec![
            "--algorithm",
            "alpha",
            "--robots",
            "20",
            "--steps",
            "300",
            "--seed",
            "12",
            "--collision-avoidance",
            "off",
        ],
        vec![
            "--algorithm",
            "alpha",
            "--robots",
            "20",
            "--steps",
            "300",
            "--seed",
            "13",
            "--control",
            "W@150",
        ],
    ]
    .iter()
    .enumerate()
    {
        let m = poses_of_run(args, "matrix", &dir.join(format!("{k}-matrix")));
        let i = poses_of_run(args, "inproc", &dir.join(format!("{k}-inproc")));
        let p = poses_of_run(args, "iceoryx2", &dir.join(format!("{k}-ipc")));
        assert!(m == i, "matrix and inproc differ for {args:?}");
        assert!(i == p, "inproc and iceoryx2 differ for {args:?}");
        let text = String::from_utf8_lossy(&m);
        assert!(
            text.contains("coherence"),
            "{args:?}: coherence never fired"
        );
        if k == 0 {
            assert!(
                text.contains("avoidance"),
                "collision avoidance never fired"
            );
        }
    }
    let o = run(&[
        "run",
        "--algorithm",
        "improved",
        "--transport",
        "matrix",
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "the matrix model is grid alpha only"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("transport"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// From 700 robots the in-process engine decides on its thread pool and writes the tick's
/// files over a copy of the world while the pool steps it: the matrix model, which has no
/// pool, must still place every robot the same.
#[test]
fn the_in_process_pool_agrees_with_the_matrix_model_at_800_robots() {
    let dir = scratch("pool");
    let args = [
        "--algorithm",
        "alpha",
        "--robots",
        "800",
        "--steps",
        "40",
        "--seed",
        "21",
    ];
    let m = poses_of_run(&args, "matrix", &dir.join("matrix"));
    let i = poses_of_run(&args, "inproc", &dir.join("inproc"));
    assert!(m == i, "matrix and inproc differ at 800 robots");
    assert_eq!(
        String::from_utf8_lossy(&i).lines().count(),
        1 + 41 * 800,
        "a pose per robot and tick"
    );
    assert!(String::from_utf8_lossy(&i).contains("coherence"));
    let _ = std::fs::remove_dir_all(&dir);
}
