use super::*;

#[test]
fn the_flag_syntax_parses_and_prints_back() {
    for s in ["3@200", "1,4,7@5", "#5@300", "50%@400"] {
        let k: KillSpec = s.parse().unwrap();
        assert_eq!(String::from(k), s);
    }
    let p: PauseSpec = "7@100+50".parse().unwrap();
    assert_eq!(
        (p.target.clone(), p.tick, p.duration),
        (Target::Ids(vec![7]), 100, 50)
    );
    assert!("7@100".parse::<PauseSpec>().is_err());
    assert_eq!(
        "x@1".parse::<KillSpec>().unwrap_err().to_string(),
        r#""x" is not ID[,ID...], #N, P% or region(X0..X1,Y0..Y1)"#
    );
    assert!(matches!(
        "150%@1".parse::<KillSpec>(),
        Err(SpecError::PercentRange(t)) if t == "150%"
    ));
}

#[test]
fn schedule_entries_outside_the_run_or_the_fleet_are_rejected() {
    let f = FaultSchedule {
        kill: vec!["3@200".parse().unwrap()],
        ..Default::default()
    };
    assert!(f.check(4, 200).is_ok());
    assert_eq!(f.check(3, 200).unwrap_err().field, "faults.kill");
    let many = FaultSchedule {
        kill: vec!["0@1".parse().unwrap(); MAX_SCHEDULED + 1],
        ..FaultSchedule::default()
    };
    let ScenarioError { field, value, .. } = many.check(3, 200).unwrap_err();
    assert_eq!(
        (field.as_str(), value),
        ("faults.kill", format!("{} entries", MAX_SCHEDULED + 1))
    );
    assert_eq!(f.check(4, 100).unwrap_err().field, "faults.kill");
    let g = FaultSchedule {
        chaos_kill_rate: 2.0,
        ..Default::default()
    };
    assert_eq!(g.check(4, 100).unwrap_err().field, "faults.chaos_kill_rate");
}

fn pauses(specs: &[&str]) -> FaultSchedule {
    FaultSchedule {
        pause: specs.iter().map(|p| p.parse().unwrap()).collect(),
        ..Default::default()
    }
}

#[test]
fn a_pause_must_end_within_the_run_and_never_overflow() {
    assert!(pauses(&["7@100+50"]).check(8, 150).is_ok());
    assert_eq!(
        pauses(&["7@100+51"]).check(8, 150).unwrap_err().field,
        "faults.pause"
    );
    assert_eq!(
        pauses(&["7@100+0"]).check(8, 150).unwrap_err().field,
        "faults.pause"
    );
    assert_eq!(
        pauses(&["7@151+1"]).check(8, 150).unwrap_err().field,
        "faults.pause"
    );
    let huge = format!("1@5+{}", u64::MAX);
    assert_eq!(
        pauses(&[&huge]).check(8, 150).unwrap_err().field,
        "faults.pause"
    );
    let e = pauses(&["8@1+1"]).check(8, 150).unwrap_err();
    assert!(e.allowed.contains("robot 8 does not exist"), "{e:?}");
}

#[test]
fn pauses_of_one_robot_may_not_overlap_or_touch() {
    assert!(pauses(&["7@100+50", "7@151+10", "6@100+50"])
        .check(8, 500)
        .is_ok());
    for pair in [
        ["7@100+50", "7@120+10"],
        ["7@100+50", "7@150+10"],
        ["7@120+10", "7@100+50"],
        ["3,7@100+50", "1,7@90+20"],
    ] {
        let e = pauses(&pair).check(8, 500).unwrap_err();
        assert_eq!(e.field, "faults.pause");
        assert!(e.allowed.contains("robot 7"), "{e:?}");
    }
    let e = pauses(&["2,2@10+5"]).check(8, 500).unwrap_err();
    assert!(e.allowed.contains("robot 2"), "{e:?}");
    // Random targets cannot be checked ahead; they are allowed to coincide.
    assert!(pauses(&["#2@100+50", "#2@110+50"]).check(8, 500).is_ok());
}

#[test]
fn targets_built_in_code_are_checked_like_parsed_ones() {
    for target in [
        Target::Ids(vec![]),
        Target::Percent(f64::NAN),
        Target::Percent(0.0),
        Target::Percent(150.0),
        Target::Count(0),
        Target::Count(9),
    ] {
        let f = FaultSchedule {
            kill: vec![KillSpec {
                target: target.clone(),
                tick: 1,
            }],
            ..Default::default()
        };
        assert_eq!(
            f.check(8, 10).unwrap_err().field,
            "faults.kill",
            "{target:?}"
        );
    }
}

#[test]
fn respawn_needs_a_delay_within_the_run_and_a_restart_budget() {
    let f = |after, max_restarts, restart_window| FaultSchedule {
        respawn_after: Some(after),
        max_restarts,
        restart_window,
        ..Default::default()
    };
    assert!(f(10, 3, 1000).check(4, 100).is_ok());
    assert_eq!(
        f(0, 3, 1000).check(4, 100).unwrap_err().field,
        "faults.respawn_after"
    );
    assert_eq!(
        f(101, 3, 1000).check(4, 100).unwrap_err().field,
        "faults.respawn_after"
    );
    assert_eq!(
        f(10, 0, 1000).check(4, 100).unwrap_err().field,
        "faults.max_restarts"
    );
    assert_eq!(
        f(10, 3, 0).check(4, 100).unwrap_err().field,
        "faults.restart_window"
    );
    // Without respawns the restart budget is unused, so 0 is fine.
    let g = FaultSchedule {
        max_restarts: 0,
        ..Default::default()
    };
    assert!(g.check(4, 100).is_ok());
    for rate in [f64::NAN, f64::INFINITY, -0.1, 1.0000001] {
        let h = FaultSchedule {
            chaos_kill_rate: rate,
            ..Default::default()
        };
        assert_eq!(h.check(4, 100).unwrap_err().field, "faults.chaos_kill_rate");
    }
}
