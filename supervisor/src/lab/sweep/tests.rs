use super::*;
use std::collections::HashSet;

#[test]
fn the_default_grid_is_the_thesis_protocol() {
    let p = plan(&SweepArgs {
        out: Some(PathBuf::from("/nonexistent/x")),
        ..Default::default()
    })
    .unwrap();
    assert_eq!(p.base.steps, DEFAULT_STEPS);
    assert_eq!(p.base.transport, Transport::Inproc);
    let g = grid(&p, &AtomicBool::new(false)).unwrap();
    let jobs: Vec<Job> = (0..g.len()).map(|i| g.job(i)).collect();
    // alpha and improved: α 1-7 at 8 robots, 1-15 at 20; beta: β 1, 2 at both sizes.
    assert_eq!(jobs.len(), (2 * (7 + 15) + 2 * 2) * 9);
    let names: HashSet<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names.len(), jobs.len(), "run folders are unique");
    assert!(jobs
        .iter()
        .all(|j| j.scenario.alpha < j.scenario.robots && j.scenario.beta < j.scenario.robots));
    assert!(jobs
        .iter()
        .filter(|j| j.scenario.algorithm == Algorithm::Beta)
        .all(|j| j.scenario.alpha == 1));
    let seeds: Vec<u64> = jobs[..9].iter().map(|j| j.scenario.seed).collect();
    assert_eq!(seeds, (1..=9).collect::<Vec<_>>());
    assert_eq!(
        (
            jobs[4].labels.placement,
            jobs[4].labels.repetition,
            jobs[4].scenario.placement.index
        ),
        (1, 1, 1)
    );
}

#[test]
fn repetitions_share_a_layout_when_the_scenario_allows_it_and_differ_by_seed() {
    let p = plan(&SweepArgs {
        algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
        sizes: Some(NumList(vec![8])),
        alphas: Some(NumList(vec![1])),
        out: Some(PathBuf::from("/nonexistent/x")),
        ..Default::default()
    })
    .unwrap();
    let g = grid(&p, &AtomicBool::new(false)).unwrap();
    let jobs: Vec<Job> = (0..g.len()).map(|i| g.job(i)).collect();
    let place = |j: &Job| crate::scenario::placement::place(&j.scenario);
    let (a, b) = (&jobs[0], &jobs[1]);
    assert_eq!((a.labels.placement, b.labels.placement), (0, 0));
    assert_ne!(
        a.scenario.seed, b.scenario.seed,
        "repetitions differ by seed"
    );
    let pos = |v: Vec<(f64, f64, f64)>| v.into_iter().map(|(x, y, _)| (x, y)).collect::<Vec<_>>();
    assert_eq!(pos(place(a)), pos(place(b)), "one layout per placement");
    assert_eq!(a.labels.layout_seed, b.labels.layout_seed);
    assert_ne!(place(a), place(&jobs[3]), "placements differ");
}

#[test]
fn bad_values_name_their_flag() {
    let base = || SweepArgs {
        out: Some(PathBuf::from("/nonexistent/x")),
        ..Default::default()
    };
    let err = |a: SweepArgs| {
        plan(&a)
            .and_then(|p| grid(&p, &AtomicBool::new(false)))
            .unwrap_err()
            .0
    };
    assert!(err(SweepArgs {
        alphas: Some(NumList(vec![0])),
        ..base()
    })
    .contains("--alphas"));
    assert!(err(SweepArgs {
        sizes: Some(NumList(vec![0])),
        ..base()
    })
    .contains("--sizes"));
    assert!(err(SweepArgs {
        jobs: Some(0),
        ..base()
    })
    .contains("--jobs"));
    assert!(err(SweepArgs {
        placements: Some(0),
        ..base()
    })
    .contains("--placements"));
    assert!(err(SweepArgs {
        repetitions: Some(0),
        ..base()
    })
    .contains("--repetitions"));
    assert!(err(SweepArgs {
        sizes: Some(NumList(vec![3])),
        alphas: Some(NumList(vec![5])),
        algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
        ..base()
    })
    .contains("--alphas"));
    assert!(err(SweepArgs {
        transport: Some(Transport::Matrix),
        algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
        ..base()
    })
    .contains("--transport"));
    assert!(err(SweepArgs {
        steps: Some(200_000_000),
        ..base()
    })
    .contains("--steps"));
}

#[test]
fn a_grid_past_the_run_limit_is_refused_naming_the_flags_that_multiply_it() {
    let big = |placements, repetitions| SweepArgs {
        placements: Some(placements),
        repetitions: Some(repetitions),
        out: Some(PathBuf::from("/nonexistent/x")),
        ..Default::default()
    };
    let e = grid(&plan(&big(u32::MAX, 3)).unwrap(), &AtomicBool::new(false))
        .unwrap_err()
        .0;
    assert!(
        e.contains("--placements")
            && e.contains("--repetitions")
            && e.contains(&crate::lab::MAX_RUNS.to_string()),
        "{e}"
    );
    assert!(e.contains("lower --placements"), "{e}");
    let e = grid(&plan(&big(3, u32::MAX)).unwrap(), &AtomicBool::new(false))
        .unwrap_err()
        .0;
    assert!(e.contains("lower --repetitions"), "{e}");
    // At the limit itself the grid is planned, and its runs are built one at a time.
    let one = SweepArgs {
        algorithms: Some(AlgorithmList(vec![Algorithm::Improved])),
        sizes: Some(NumList(vec![8])),
        alphas: Some(NumList(vec![1])),
        ..big(1, crate::lab::MAX_RUNS as u32)
    };
    let g = grid(&plan(&one).unwrap(), &AtomicBool::new(false)).unwrap();
    assert_eq!(g.len() as u64, crate::lab::MAX_RUNS);
    assert_eq!(
        g.job(g.len() - 1).labels.repetition,
        crate::lab::MAX_RUNS as u32 - 1
    );
}
