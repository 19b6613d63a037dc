use super::*;

#[test]
fn long_values_and_lines_are_shown_short_and_ranges_one_way() {
    assert_eq!(shown("111"), "111");
    let big = format!("1{}", "0".repeat(308));
    assert_eq!(shown(&big), "1e308");
    let long = "x".repeat(1000);
    assert!(shown(&long).ends_with("… (1000 characters)"));
    let text = format!("robots = {}", "9".repeat(200_000));
    let e = Scenario::from_toml(&text).unwrap_err();
    assert!(e.len() < 2000, "{} characters", e.len());
    let s = Scenario {
        timing: Timing::Async,
        ..Scenario::default()
    };
    let jitter = |v: f64| {
        let mut t = s.clone();
        t.asynchronous.jitter = v;
        t.validate().unwrap_err().allowed
    };
    assert_eq!(jitter(f64::NAN), jitter(1.0));
    assert_eq!(jitter(-1.0), "0..1 (1 excluded)");
}

#[test]
fn defaults_are_valid_and_round_trip_through_toml() {
    let s = Scenario::default();
    s.validate().unwrap();
    let text = toml::to_string(&s).unwrap();
    assert_eq!(Scenario::from_toml(&text).unwrap(), s);
}

#[test]
fn a_python_algorithm_parses_from_a_string_and_round_trips_as_a_table() {
    let a: Algorithm = "python:ctl/my.py:Mine".parse().unwrap();
    let p = a.python().unwrap();
    assert_eq!(
        (p.path.to_str(), p.class.as_deref(), p.grid),
        (Some("ctl/my.py"), Some("Mine"), false)
    );
    assert_eq!(a.to_string(), "python:ctl/my.py:Mine");
    let b: Algorithm = "python:/x/y.py".parse().unwrap();
    assert_eq!(b.python().unwrap().class, None);
    assert!("python:".parse::<Algorithm>().is_err());
    assert!("python:a.py:not a class".parse::<Algorithm>().is_err());
    let s = Scenario::from_toml(
        "algorithm = \"python:a.py:A\"\n[[overrides]]\nrobots = [1]\nalgorithm = \"beta\"\n",
    )
    .unwrap();
    assert_eq!(
        s.algorithm,
        Algorithm::Python(PythonController {
            path: "a.py".into(),
            class: Some("A".into()),
            grid: false
        })
    );
    assert_eq!(s.algorithm_of(1), &Algorithm::Beta);
    assert_eq!(s.algorithm_of(0), &s.algorithm);
    let mut g = s.clone();
    if let Algorithm::Python(p) = &mut g.algorithm {
        p.grid = true;
    }
    // The resolved form (with the grid flag) survives TOML and JSON.
    let back = Scenario::from_toml(&toml::to_string(&g).unwrap()).unwrap();
    assert_eq!(back, g);
    assert!(back.algorithm.is_grid());
    let json: Scenario = serde_json::from_str(&serde_json::to_string(&g).unwrap()).unwrap();
    assert_eq!(json, g);
    assert!(Scenario::from_toml("algorithm = \"gamma\"")
        .unwrap_err()
        .contains("python:FILE.py"));
}

#[test]
fn overrides_name_robots_of_the_fleet_once_and_move_like_the_rest() {
    let with = |robots: Vec<u32>, algorithm: Algorithm| Scenario {
        robots: 4,
        alpha: 1,
        overrides: vec![Override { robots, algorithm }],
        ..Scenario::default()
    };
    assert_eq!(with(vec![1, 2], Algorithm::Beta).validate(), Ok(()));
    assert_eq!(
        with(vec![4], Algorithm::Beta).validate().unwrap_err().field,
        "overrides.robots"
    );
    assert_eq!(
        with(vec![], Algorithm::Beta).validate().unwrap_err().field,
        "overrides.robots"
    );
    assert_eq!(
        with(vec![1, 1], Algorithm::Beta)
            .validate()
            .unwrap_err()
            .field,
        "overrides.robots"
    );
    assert_eq!(
        with(vec![1], Algorithm::Alpha)
            .validate()
            .unwrap_err()
            .field,
        "overrides.algorithm"
    );
}

#[test]
fn unknown_keys_and_bad_values_are_named() {
    assert!(Scenario::from_toml("robotz = 3")
        .unwrap_err()
        .contains("robotz"));
    let s = Scenario {
        alpha: 20,
        ..Scenario::default()
    };
    assert_eq!(s.validate().unwrap_err().field, "alpha");
    let s = Scenario {
        avoid_radius: 2.0,
        ..Scenario::default()
    };
    assert_eq!(s.validate().unwrap_err().field, "avoid_radius");
    let s = Scenario {
        radius: f64::NAN,
        ..Scenario::default()
    };
    assert_eq!(s.validate().unwrap_err().field, "radius");
    assert!(Scenario::from_toml("noise = \"thesis:150\"")
        .unwrap_err()
        .contains("noise"));
}

#[test]
fn follow_options_parse_from_their_names_and_todays_reading_is_reachable() {
    let s = Scenario::from_toml(
        "follow_heading = \"bom\"\nfollow_timing = \"signal\"\nfollow_priority = \"pair\"\nlone_turn = \"uturn\"",
    )
    .unwrap();
    assert_eq!(
        (
            s.follow_heading,
            s.follow_timing,
            s.follow_priority,
            s.lone_turn
        ),
        (
            FollowHeading::Bom,
            FollowTiming::Signal,
            FollowPriority::Pair,
            LoneTurn::Uturn
        )
    );
    s.validate().unwrap();
    assert_eq!("exact".parse::<FollowHeading>(), Ok(FollowHeading::Exact));
    assert_eq!(
        "late".parse::<FollowTiming>(),
        Err("one of sensed, signal".to_string())
    );
    assert_eq!(FollowPriority::Chain.to_string(), "chain");
}

#[test]
fn noise_and_control_parse_from_their_flag_syntax() {
    assert_eq!("none".parse::<Noise>().unwrap(), Noise::None);
    assert_eq!(
        "thesis:25".parse::<Noise>().unwrap(),
        Noise::Thesis { percent: 25.0 }
    );
    assert_eq!(
        "gaussian:0.05".parse::<Noise>().unwrap(),
        Noise::Gaussian { sigma: 0.05 }
    );
    assert!("gaussian:-1".parse::<Noise>().is_err());
    assert!("thesis".parse::<Noise>().is_err());
    assert_eq!(
        "N@100".parse::<ControlInput>().unwrap(),
        ControlInput {
            heading_deg: 90.0,
            from_tick: 100
        }
    );
    assert_eq!(
        "45.5@3".parse::<ControlInput>().unwrap(),
        ControlInput {
            heading_deg: 45.5,
            from_tick: 3
        }
    );
    assert!("45".parse::<ControlInput>().is_err());
}

/// The field a TOML text is rejected for, by the parser or by `validate`.
fn rejected_field(text: &str) -> String {
    match Scenario::from_toml(text) {
        Err(e) => format!("parse: {e}"),
        Ok(s) => s
            .validate()
            .map_or_else(|e| e.field, |()| "accepted".into()),
    }
}

#[test]
fn every_hostile_value_is_named_by_its_field() {
    for (text, field) in [
        ("robots = 0", "robots"),
        ("robots = 1000001", "robots"),
        ("steps = 100000001", "steps"),
        ("alpha = 0", "alpha"),
        ("robots = 5\nalpha = 5", "alpha"),
        ("robots = 100\nalpha = 33", "alpha"),
        ("robots = 1\nalpha = 2", "alpha"),
        ("robots = 1\nbeta = 2", "beta"),
        ("beta = 0", "beta"),
        ("robots = 100\nbeta = 40", "beta"),
        ("radius = 0.0", "radius"),
        ("radius = -1.0", "radius"),
        ("radius = nan", "radius"),
        ("radius = inf", "radius"),
        ("radius = -inf", "radius"),
        ("radius = 1e10", "radius"),
        ("step_length = 0.0", "step_length"),
        ("step_length = 1.0", "step_length"),
        ("step_length = nan", "step_length"),
        ("avoid_radius = 1.0", "avoid_radius"),
        ("avoid_radius = -0.0", "avoid_radius"),
        ("avoid_radius = nan", "avoid_radius"),
        ("bridge_inner_radius = 1.5", "bridge_inner_radius"),
        ("bridge_inner_radius = inf", "bridge_inner_radius"),
        ("noise = \"gaussian:1e10\"", "noise"),
        ("control = \"400@1\"", "control"),
        ("control = \"-361@1\"", "control"),
        ("control = \"90@501\"", "control"),
        ("algorithm = \"alpha\"\ncontrol = \"45@10\"", "control"),
        ("deadline_ms = 0", "deadline_ms"),
        ("deadline_ms = 3600001", "deadline_ms"),
        ("transport = \"matrix\"", "transport"),
        ("out = \"\"", "out"),
        ("[placement]\nspread = 0.0", "placement.spread"),
        ("[placement]\nspread = nan", "placement.spread"),
        (
            "[placement]\nmin_separation = 0.8",
            "placement.min_separation",
        ),
        (
            "[placement]\nmin_separation = -inf",
            "placement.min_separation",
        ),
        ("[faults]\nkill = [\"20@5\"]", "faults.kill"),
        ("[faults]\nkill = [\"#21@5\"]", "faults.kill"),
        ("[faults]\nkill = [\"3@501\"]", "faults.kill"),
        ("[faults]\npause = [\"3@5+0\"]", "faults.pause"),
        ("[faults]\npause = [\"3@450+51\"]", "faults.pause"),
        ("[faults]\npause = [\"3@5+10\", \"3@10+1\"]", "faults.pause"),
        ("[faults]\nrespawn_after = 0", "faults.respawn_after"),
        ("[faults]\nrespawn_after = 501", "faults.respawn_after"),
        (
            "[faults]\nrespawn_after = 5\nmax_restarts = 0",
            "faults.max_restarts",
        ),
        ("[faults]\nrestart_window = 0", "faults.restart_window"),
        ("[faults]\nchaos_kill_rate = 2.0", "faults.chaos_kill_rate"),
        ("[faults]\nchaos_kill_rate = nan", "faults.chaos_kill_rate"),
        // Faults signal processes: the in-process engines refuse them.
        (
            "transport = \"inproc\"\n[faults]\nkill = [\"3@5\"]",
            "faults.kill",
        ),
        (
            "transport = \"inproc\"\n[faults]\npause = [\"3@5+2\"]",
            "faults.pause",
        ),
        (
            "transport = \"matrix\"\nalgorithm = \"alpha\"\n[faults]\nrespawn_after = 5",
            "faults.respawn_after",
        ),
        (
            "transport = \"inproc\"\n[faults]\nchaos_kill_rate = 0.1",
            "faults.chaos_kill_rate",
        ),
        ("[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:7447\"", "keys"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b/*\"\nendpoint = \"quic/h:7447\"", "hosts.name"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"tcp/h:7447\"", "hosts.endpoint"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:0\"", "hosts.endpoint"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\nrobots = 21", "hosts.robots"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\nrobots = 0", "hosts.robots"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\npercent = 101.0", "hosts.percent"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\npercent = nan", "hosts.percent"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\nrobots = 2\npercent = 5.0", "hosts.percent"),
        ("keys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/i:1\"", "hosts.name"),
        ("transport = \"inproc\"\nkeys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"", "hosts"),
    ] {
        assert_eq!(rejected_field(text), field, "{text}");
    }
}

#[test]
fn hosts_take_the_last_ids_by_count_percentage_or_an_equal_share() {
    let s = Scenario::from_toml(
        "robots = 40\nkeys = \"k\"\n[[hosts]]\nname = \"b\"\nendpoint = \"quic/h:1\"\nrobots = 10\n[[hosts]]\nname = \"c\"\nendpoint = \"quic/i:1\"\npercent = 25.0\n[[hosts]]\nname = \"d\"\nendpoint = \"quic/j:1\"",
    )
    .unwrap();
    assert_eq!(s.validate(), Ok(()));
    assert_eq!(s.host_shares(), vec![10, 10, 10]);
    assert_eq!(s.host_ids(), vec![10..20, 20..30, 30..40]);
}

#[test]
fn values_at_the_edges_of_their_ranges_are_accepted() {
    for text in [
        "robots = 1",
        "robots = 1\nalpha = 1\nbeta = 1",
        "robots = 2\nalpha = 1",
        "robots = 33\nalpha = 32\nbeta = 32",
        "robots = 1000\nalpha = 32",
        "steps = 0",
        "steps = 0\ncontrol = \"N@0\"",
        "radius = 1e9\nstep_length = 1.0\navoid_radius = 1.0\nbridge_inner_radius = 2.0",
        "noise = \"thesis:99.9\"",
        "noise = \"gaussian:0\"",
        "control = \"-360@500\"",
        "algorithm = \"alpha\"\ncontrol = \"-90@0\"",
        "deadline_ms = 1",
        "[placement]\nindex = 4294967295\nspread = 1.0\nmin_separation = 0.0",
        "[faults]\nkill = [\"19@500\", \"#20@0\", \"100%@3\"]\npause = [\"7@0+500\"]",
        "[faults]\npause = [\"7@1+10\", \"7@12+1\", \"8@1+10\"]",
        "[faults]\nrespawn_after = 500\nmax_restarts = 1\nrestart_window = 1",
        "[faults]\nchaos_kill_rate = 1.0",
        "seed = 18446744073709551615",
    ] {
        assert_eq!(rejected_field(text), "accepted", "{text}");
    }
}

#[test]
fn unknown_keys_and_wrong_types_are_rejected_by_the_parser_with_the_key() {
    for (text, key) in [
        ("robotz = 3", "robotz"),
        ("[placement]\nindx = 1", "indx"),
        ("[faults]\nkil = []", "kil"),
        ("[extra]\nx = 1", "extra"),
        ("robots = \"many\"", "robots"),
        ("robots = -1", "robots"),
        ("robots = 4294967296", "robots"),
        ("radius = \"1\"", "radius"),
        ("poses = 1", "poses"),
        ("algorithm = \"gamma\"", "algorithm"),
        ("transport = \"tcp\"", "transport"),
        ("follow_heading = \"sector\"", "follow_heading"),
        ("follow_timing = \"late\"", "follow_timing"),
        ("follow_priority = 1", "follow_priority"),
        ("lone_turn = \"spin\"", "lone_turn"),
        ("noise = \"thesis:nan\"", "noise"),
        ("control = \"nan@1\"", "control"),
        ("[faults]\nkill = [\"nan%@1\"]", "kill"),
        ("[faults]\nkill = \"3@1\"", "kill"),
    ] {
        let e = Scenario::from_toml(text).expect_err(text);
        assert!(e.contains(key), "{text}: {e}");
    }
}

#[test]
fn async_settings_that_would_stop_a_clock_or_go_back_in_time_are_rejected() {
    for (text, field) in [
        ("[asynchronous]\njitter = 1.0", "asynchronous.jitter"),
        (
            "[asynchronous]\ndrift_ppm = 1000000.0",
            "asynchronous.drift_ppm",
        ),
        (
            "[asynchronous]\nradio_loss = nan",
            "asynchronous.radio_loss",
        ),
        (
            "[asynchronous]\nradio_delay = \"50000+20000\"",
            "asynchronous.radio_delay",
        ),
    ] {
        assert_eq!(rejected_field(text), field, "{text}");
    }
    for text in [
        "[asynchronous]\njitter = 0.999\ndrift_ppm = 999999.0",
        "[asynchronous]\nradio_delay = \"40000+20000\"",
    ] {
        assert_eq!(rejected_field(text), "accepted", "{text}");
    }
    // A delay built in code with a negative part whose sum looks fine.
    let mut s = Scenario::default();
    s.asynchronous.radio_delay = Delay {
        fixed_ms: -10.0,
        random_ms: 20.0,
        ..Delay::default()
    };
    assert_eq!(s.validate().unwrap_err().field, "asynchronous.radio_delay");
}

#[test]
fn radio_loss_models_are_read_in_either_timing_and_bad_ones_name_the_key() {
    for (text, field) in [
        (
            "[asynchronous]\nradio_loss = 1.5",
            "asynchronous.radio_loss",
        ),
        (
            "[asynchronous]\nradio_loss = -0.1",
            "asynchronous.radio_loss",
        ),
        (
            "timing = \"async\"\n[asynchronous]\nradio_loss = \"distance:0,0.5\"",
            "asynchronous.radio_loss",
        ),
        ("[asynchronous]\nradio_loss = \"ge:0.1,0.2,0\"", "parse"),
        (
            "[asynchronous]\nradio_loss = \"ge:0.1,0.2,0,0.9\"",
            "accepted",
        ),
        (
            "[asynchronous]\nradio_loss = \"distance:0,0.5\"",
            "accepted",
        ),
        (
            "timing = \"async\"\n[asynchronous]\nradio_loss = \"ge:0.1,0.2,0,0.9\"",
            "accepted",
        ),
        ("[asynchronous]\nradio_loss = 0.25", "accepted"),
    ] {
        let got = rejected_field(text);
        assert!(got.starts_with(field), "{text}: {got}");
    }
    // A model's parse error says the key and what is allowed.
    let e = Scenario::from_toml("[asynchronous]\nradio_loss = \"ge:0.1\"").unwrap_err();
    let e = e.to_string();
    assert!(e.contains("radio_loss") && e.contains("ge:P_GB"), "{e}");
    // A probability stays a number in TOML, so older files and outputs read the same.
    let s = Scenario::from_toml("[asynchronous]\nradio_loss = 0.25").unwrap();
    assert!(toml::to_string(&s).unwrap().contains("radio_loss = 0.25"));
}

#[test]
fn radio_delay_models_read_their_parameters_and_bad_ones_name_the_key() {
    use super::DelayShape;
    let d: Delay = "normal:20,5".parse().unwrap();
    assert_eq!(
        (d.fixed_ms, d.random_ms, d.shape),
        (20.0, 5.0, DelayShape::Normal)
    );
    let d: Delay = "uniform:10,30".parse().unwrap();
    assert_eq!(
        (d.fixed_ms, d.random_ms, d.shape),
        (10.0, 20.0, DelayShape::Uniform)
    );
    assert_eq!(
        String::from("lognormal:20,0.5".parse::<Delay>().unwrap()),
        "lognormal:20,0.5"
    );
    for text in ["uniform:30,10", "normal:20", "pareto:1,2", "normal:-1,2"] {
        let e = text.parse::<Delay>().unwrap_err().to_string();
        assert!(e.contains("lognormal:MEDIAN,SIGMA"), "{text}: {e}");
    }
    for (text, field) in [
        (
            "[asynchronous]\nradio_delay = \"lognormal:20,6\"",
            "asynchronous.radio_delay",
        ),
        (
            "[asynchronous]\nradio_delay = \"normal:70000,1\"",
            "asynchronous.radio_delay",
        ),
        ("[asynchronous]\nradio_delay = \"normal:50,10\"", "accepted"),
        ("[asynchronous]\nradio_delay = \"uniform:1,2\"", "accepted"),
    ] {
        assert_eq!(rejected_field(text), field, "{text}");
    }
}

mod properties {
    use super::super::*;
    use proptest::prelude::*;

    /// A TOML value literal of any type, biased toward the ones the scenario uses.
    fn literal() -> BoxedStrategy<String> {
        prop_oneof![
            any::<i64>().prop_map(|v| v.to_string()),
            (0i64..40).prop_map(|v| v.to_string()),
            any::<f64>().prop_map(|v| format!("{v:?}")),
            (0.0f64..2.0).prop_map(|v| format!("{v:?}")),
            prop_oneof![
                Just("nan"),
                Just("+inf"),
                Just("-inf"),
                Just("-0.0"),
                Just("1e400"),
                Just("true"),
                Just("false"),
                Just("[]"),
                Just("{}"),
            ]
            .prop_map(String::from),
            prop_oneof![
                Just("alpha"),
                Just("alpha-grid"),
                Just("alpha-continuous"),
                Just("beta"),
                Just("improved"),
                Just("exact"),
                Just("bom"),
                Just("sensed"),
                Just("signal"),
                Just("chain"),
                Just("pair"),
                Just("uturn"),
                Just("keep"),
                Just("iceoryx2"),
                Just("inproc"),
                Just("matrix"),
                Just("lockstep"),
                Just("async"),
                Just("20+10"),
                Just("-1+5"),
                Just("none"),
                Just("thesis:25"),
                Just("thesis:nan"),
                Just("gaussian:0.05"),
                Just("gaussian:-1"),
                Just("N@10"),
                Just("45@10"),
                Just("inf@1"),
                Just("out-folder"),
                Just(""),
            ]
            .prop_map(|s| format!("{s:?}")),
            "\\PC{0,12}".prop_map(|s| format!("{s:?}")),
            prop::collection::vec(fault_spec(), 0..4).prop_map(|v| format!("[{}]", v.join(", "))),
        ]
        .boxed()
    }

    /// A kill or pause string, mostly well-formed.
    fn fault_spec() -> BoxedStrategy<String> {
        let target = prop_oneof![
            (0u32..25).prop_map(|i| i.to_string()),
            (0u32..25, 0u32..25).prop_map(|(a, b)| format!("{a},{b}")),
            (0u32..25).prop_map(|n| format!("#{n}")),
            (-10.0f64..120.0).prop_map(|p| format!("{p}%")),
            "\\PC{0,5}",
        ];
        prop_oneof![
            (target.clone(), 0u64..600).prop_map(|(t, k)| format!("{t}@{k}")),
            (target, 0u64..600, 0u64..600).prop_map(|(t, k, d)| format!("{t}@{k}+{d}")),
            any::<u64>().prop_map(|d| format!("1@1+{d}")),
        ]
        .prop_map(|s| format!("{s:?}"))
        .boxed()
    }

    const KEYS: &[&str] = &[
        "robots",
        "steps",
        "seed",
        "algorithm",
        "alpha",
        "beta",
        "radius",
        "step_length",
        "noise",
        "avoid_radius",
        "bridge_inner_radius",
        "collision_avoidance",
        "bridge_avoidance",
        "follow_heading",
        "follow_timing",
        "follow_priority",
        "lone_turn",
        "control",
        "transport",
        "timing",
        "deadline_ms",
        "tick_period_ms",
        "affinity",
        "spawn",
        "robots_per_port_worker",
        "out",
        "poses",
        "robot_processes",
        "bogus",
    ];
    const ASYNC: &[&str] = &[
        "physics_hz",
        "time_scale",
        "sense_hz",
        "control_hz",
        "jitter",
        "drift_ppm",
        "radio_delay",
        "radio_loss",
        "liveness_ms",
        "bogus",
    ];
    const PLACEMENT: &[&str] = &["index", "spread", "min_separation", "bogus"];
    const FAULTS: &[&str] = &[
        "kill",
        "pause",
        "respawn_after",
        "max_restarts",
        "restart_window",
        "chaos_kill_rate",
        "bogus",
    ];

    fn lines(keys: &'static [&'static str]) -> impl Strategy<Value = String> {
        prop::collection::vec((prop::sample::select(keys), literal()), 0..6).prop_map(|kv| {
            kv.into_iter()
                .map(|(k, v)| format!("{k} = {v}\n"))
                .collect::<String>()
        })
    }

    /// Scenario-shaped TOML: known and unknown keys, any value types, optional tables.
    fn tomlish() -> impl Strategy<Value = String> {
        (
            lines(KEYS),
            prop::option::of(lines(PLACEMENT)),
            prop::option::of(lines(FAULTS)),
            prop::option::of(lines(ASYNC)),
        )
            .prop_map(|(top, placement, faults, asynchronous)| {
                let mut t = top;
                if let Some(a) = asynchronous {
                    t.push_str("[asynchronous]\n");
                    t.push_str(&a);
                }
                if let Some(p) = placement {
                    t.push_str("[placement]\n");
                    t.push_str(&p);
                }
                if let Some(f) = faults {
                    t.push_str("[faults]\n");
                    t.push_str(&f);
                }
                t
            })
    }

    /// Any accepted scenario survives a TOML round trip unchanged and still valid.
    fn round_trips(text: &str) -> Result<bool, TestCaseError> {
        let Ok(s) = Scenario::from_toml(text) else {
            return Ok(false);
        };
        if s.validate().is_err() {
            return Ok(false);
        }
        let back = toml::to_string(&s)
            .map_err(|e| TestCaseError::fail(format!("serialising {s:?}: {e}")))?;
        let again = Scenario::from_toml(&back)
            .map_err(|e| TestCaseError::fail(format!("reparsing {back:?}: {e}")))?;
        prop_assert_eq!(&again, &s, "{}", back);
        prop_assert!(again.validate().is_ok());
        Ok(true)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]

        #[test]
        fn the_parser_never_panics_on_arbitrary_text(text in "\\PC{0,200}") {
            round_trips(&text)?;
        }

        #[test]
        fn the_parser_never_panics_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            round_trips(&String::from_utf8_lossy(&bytes))?;
        }

        #[test]
        fn accepted_toml_ish_scenarios_survive_a_round_trip(text in tomlish()) {
            round_trips(&text)?;
        }

        #[test]
        fn scenarios_built_from_arbitrary_fields_validate_without_panic_and_round_trip(s in scenario()) {
            if s.validate().is_ok() {
                let text = toml::to_string(&s).map_err(|e| TestCaseError::fail(e.to_string()))?;
                prop_assert!(round_trips(&text)?, "{}", text);
            }
        }

        #[test]
        fn edited_scenario_files_never_panic_and_round_trip_when_accepted(
            s in scenario(),
            edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..4, literal()), 0..3),
        ) {
            let Ok(text) = toml::to_string(&s) else { return Ok(()) };
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            for (at, how, value) in edits {
                if lines.is_empty() {
                    break;
                }
                let i = at.index(lines.len());
                match how {
                    // Another value for the same key.
                    0 | 1 => if let Some((k, _)) = lines[i].split_once(" = ") {
                        lines[i] = format!("{k} = {value}");
                    },
                    2 => { lines.remove(i); }
                    _ => lines.insert(i, format!("bogus = {value}")),
                }
            }
            round_trips(&lines.join("\n"))?;
        }
    }

    /// Each field is the default's or, now and then, an arbitrary (often hostile) one.
    fn scenario() -> BoxedStrategy<Scenario> {
        fn maybe<T: std::fmt::Debug>(
            s: impl Strategy<Value = T>,
        ) -> impl Strategy<Value = Option<T>> {
            prop::option::weighted(0.12, s)
        }
        let small = || prop_oneof![4 => 0u32..40, 1 => any::<u32>()];
        let ticks = || prop_oneof![4 => 0u64..700, 1 => any::<u64>()];
        (
            (
                maybe(small()),
                maybe(ticks()),
                maybe(any::<u64>()),
                maybe(prop::sample::select(vec![
                    Algorithm::Alpha,
                    Algorithm::AlphaContinuous,
                    Algorithm::Beta,
                    Algorithm::Improved,
                ])),
                maybe(small()),
                maybe(small()),
            )
                .boxed(),
            (
                maybe(float()),
                maybe(float()),
                maybe(float()),
                maybe(float()),
                maybe(prop_oneof![
                    Just(Noise::None),
                    float().prop_map(|percent| Noise::Thesis {
                        percent: percent * 50.0
                    }),
                    float().prop_map(|sigma| Noise::Gaussian { sigma }),
                ]),
                maybe((float(), ticks()).prop_map(|(h, t)| ControlInput {
                    heading_deg: if h.is_finite() {
                        (h * 200.0).round()
                    } else {
                        h
                    },
                    from_tick: t,
                })),
            )
                .boxed(),
            (
                maybe(prop::sample::select(vec![
                    Transport::Iceoryx2,
                    Transport::Inproc,
                    Transport::Matrix,
                ])),
                maybe(prop_oneof![0u64..5000, any::<u64>()]),
                maybe((any::<u32>(), float(), float())),
                maybe(prop_oneof![
                    Just(std::path::PathBuf::new()),
                    "[a-z/]{1,12}".prop_map(std::path::PathBuf::from),
                ]),
                any::<bool>(),
            )
                .boxed(),
            (
                maybe(prop::collection::vec(fault_spec(), 1..3)),
                maybe(prop::collection::vec(fault_spec(), 1..3)),
                maybe(ticks()),
                maybe(small()),
                maybe(ticks()),
                maybe(float()),
            )
                .boxed(),
        )
            .prop_map(|(a, b, c, d)| {
                let mut s = Scenario::default();
                macro_rules! set {
                    ($($v:expr => $f:expr),* $(,)?) => { $( if let Some(v) = $v { $f = v; } )* };
                }
                set!(a.0 => s.robots, a.1 => s.steps, a.2 => s.seed, a.3 => s.algorithm,
                    a.4 => s.alpha, a.5 => s.beta, b.0 => s.radius, b.1 => s.step_length,
                    b.2 => s.avoid_radius, b.3 => s.bridge_inner_radius, b.4 => s.noise,
                    c.0 => s.transport, c.1 => s.deadline_ms,
                    d.3 => s.faults.max_restarts, d.4 => s.faults.restart_window,
                    d.5 => s.faults.chaos_kill_rate);
                s.faults.respawn_after = d.2;
                s.control = b.5.or(s.control);
                if let Some((index, spread, min_separation)) = c.2 {
                    s.placement = Placement {
                        index,
                        spread,
                        min_separation,
                        seed: None,
                    };
                }
                s.out = c.3.or(s.out);
                s.poses = c.4;
                // Kill and pause strings that parse; the others are the parser's business.
                let unquote = |v: &String| v.trim_matches('"').to_string();
                s.faults.kill =
                    d.0.unwrap_or_default()
                        .iter()
                        .filter_map(|k| unquote(k).parse().ok())
                        .collect();
                s.faults.pause =
                    d.1.unwrap_or_default()
                        .iter()
                        .filter_map(|p| unquote(p).parse().ok())
                        .collect();
                s
            })
            .boxed()
    }

    /// Floats with the hostile ones well represented.
    fn float() -> BoxedStrategy<f64> {
        prop_oneof![
            4 => 0.0f64..1.5,
            1 => any::<f64>(),
            1 => prop_oneof![
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(f64::NEG_INFINITY),
                Just(-0.0),
                Just(f64::MIN_POSITIVE),
                Just(5e-324),
                Just(f64::MAX),
            ],
        ]
        .boxed()
    }
}

mod table {
    use super::super::settings::{markdown, setting, table, Syntax};
    use super::super::Scenario;

    #[test]
    fn every_setting_has_its_own_key_and_flag_and_its_shown_default_reads_back() {
        let rows = table();
        let mut keys: Vec<&str> = rows.iter().map(|r| r.key).collect();
        let mut flags: Vec<&str> = rows.iter().filter_map(|r| r.flag.as_deref()).collect();
        let (k, f) = (keys.len(), flags.len());
        keys.sort_unstable();
        keys.dedup();
        flags.sort_unstable();
        flags.dedup();
        assert_eq!((keys.len(), flags.len()), (k, f), "a key or a flag twice");
        assert!(k > 40 && f > 40, "{k} settings, {f} flags");
        let default = Scenario::default();
        for r in rows {
            // Only the async table's settings are refused in lockstep, but for the
            // radio's loss and delay, which lockstep draws per link.
            let link = ["asynchronous.radio_loss", "asynchronous.radio_delay"];
            assert_eq!(
                r.async_only,
                r.key.starts_with("asynchronous.") && !link.contains(&r.key),
                "{}",
                r.key
            );
            assert_eq!(r.shown(&default), r.default, "{}", r.key);
            if r.flag.is_none() || r.syntax != Syntax::Plain && r.syntax != Syntax::Millis {
                continue;
            }
            if r.default == "none" || r.unset.is_some() {
                continue; // no value to write back
            }
            let mut s = Scenario::default();
            assert_eq!(
                r.apply(&mut s, std::slice::from_ref(&r.default)),
                Ok(None),
                "{}",
                r.key
            );
            assert_eq!(
                s, default,
                "{}: {:?} reads back as another value",
                r.key, r.default
            );
        }
        assert_eq!(setting("hosts.name").map(|r| r.key), Some("hosts"));
        assert_eq!(
            setting("asynchronous.drift_ppm").and_then(|r| r.flag.as_deref()),
            Some("--drift")
        );
        assert!(setting("placement.spread").is_some_and(|r| r.flag.is_none()));
    }

    /// The block of `docs/run.md` between its settings-table markers.
    fn documented() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/run.md");
        let text = std::fs::read_to_string(path).expect("docs/run.md");
        let (_, rest) = text
            .split_once("<!-- settings table: begin -->\n")
            .expect("docs/run.md has the settings-table markers");
        let (table, _) = rest
            .split_once("<!-- settings table: end -->")
            .expect("the end marker");
        table.to_string()
    }

    #[test]
    fn the_settings_table_of_docs_run_md_is_the_code_s() {
        let code = markdown();
        assert!(
            documented() == code,
            "docs/run.md's settings table differs from the code's; put this between its markers:\n{code}"
        );
    }
}
