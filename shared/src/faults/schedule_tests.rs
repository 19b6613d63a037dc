use super::*;

fn parse(text: &str) -> FaultSchedule {
    toml::from_str(text).unwrap()
}

#[test]
fn a_toml_schedule_maps_kills_pauses_and_respawns_and_keeps_radio_faults_apart() {
    let f = parse(
        r##"
        [[schedule]]
        kind = "kill"
        robots = [1, 2]
        at = 10
        [[schedule]]
        kind = "pause"
        robots = "#2"
        at = 20
        for = 5
        [[schedule]]
        kind = "respawn"
        for = 7
        [[schedule]]
        kind = "mute"
        robots = [3]
        at = 4
        for = 6
        [[schedule]]
        kind = "partition"
        line = { x = 1.5 }
        at = 8
        for = 2
        "##,
    );
    assert!(f.check(5, 100).is_ok(), "{:?}", f.check(5, 100));
    assert!(!f.is_empty());
    let e = f.expanded();
    assert!(e.schedule.is_empty());
    assert_eq!(e.kill, ["1,2@10".parse().unwrap()]);
    assert_eq!(e.pause, ["#2@20+5".parse().unwrap()]);
    assert_eq!(e.respawn_after, Some(7));
    let r = f.radio(1, 5);
    let b =
        parse("[[schedule]]\nkind = \"sensor-bias\"\nrobots = [2]\nscale = 1.5\nat = 1\nfor = 3");
    assert!(b.check(4, 100).is_ok());
    assert_eq!(
        b.radio(1, 4)[0].bias,
        Some(Bias {
            scale: 1.5,
            offset: 0.0
        })
    );
    for bad in ["scale = 0", "offset = inf"] {
        let t =
            format!("[[schedule]]\nkind = \"sensor-bias\"\nrobots = [2]\n{bad}\nat = 1\nfor = 3");
        assert!(parse(&t)
            .check(4, 100)
            .unwrap_err()
            .field
            .starts_with("faults.schedule[0]."));
    }
    let k = "[[schedule]]\nkind = \"kill\"\nrobots = [2]\nat = 1\nfor = 3";
    assert_eq!(
        parse(k).check(4, 100).unwrap_err().field,
        "faults.schedule[0].for"
    );
    let t = "[[schedule]]\nkind = \"mute\"\nrobots = [2]\nscale = 2\nat = 1\nfor = 3";
    assert_eq!(
        parse(t).check(4, 100).unwrap_err().field,
        "faults.schedule[0].scale"
    );
    assert_eq!(r.len(), 2);
    assert_eq!(
        (r[0].kind, &r[0].robots[..]),
        (RadioFaultKind::Mute, &[3][..])
    );
    assert_eq!(r[1].line, Some(Line::X(1.5)));
    assert!((r[1].active(9), r[1].active(10)) == (true, true));
    assert!(!r[1].active(8) && !r[1].active(11));
    // "#N" draws N robots from the seed, the same each time.
    let d = parse("[[schedule]]\nkind = \"deaf\"\nrobots = \"#3\"\nat = 1\nfor = 1");
    assert!(d.check(10, 100).is_ok());
    let picked = d.radio(7, 10)[0].robots.clone();
    assert_eq!(picked.len(), 3);
    assert!(picked.windows(2).all(|w| w[0] < w[1]) && picked[2] < 10);
    assert_eq!(d.radio(7, 10)[0].robots, picked);
    assert!((0..20).any(|seed| d.radio(seed, 10)[0].robots != picked));
    let p =
        "[[schedule]]\nkind = \"partition\"\nrobots = \"#1\"\nline = { x = 0 }\nat = 1\nfor = 1";
    assert_eq!(
        parse(p).check(4, 100).unwrap_err().field,
        "faults.schedule[0].robots"
    );
    // Only radio faults: nothing for the fleet to do.
    assert!(
        parse("[[schedule]]\nkind = \"deaf\"\nrobots = [0]\nat = 1\nfor = 1")
            .expanded()
            .is_empty()
    );
}

#[test]
fn a_bad_entry_is_refused_naming_its_key() {
    for (text, key) in [
        (
            "kind = \"mute\"\nrobots = [9]\nat = 1\nfor = 1",
            "faults.schedule[0].robots",
        ),
        (
            "kind = \"mute\"\nrobots = \"#5\"\nat = 1\nfor = 1",
            "faults.schedule[0].robots",
        ),
        (
            "kind = \"deaf\"\nat = 1\nfor = 1",
            "faults.schedule[0].robots",
        ),
        (
            "kind = \"deaf\"\nrobots = [1]\nat = 1",
            "faults.schedule[0].for",
        ),
        (
            "kind = \"mute\"\nrobots = [1]\nat = 99\nfor = 5",
            "faults.schedule[0].for",
        ),
        (
            "kind = \"kill\"\nrobots = [1]\nat = 101",
            "faults.schedule[0].at",
        ),
        (
            "kind = \"partition\"\nat = 1\nfor = 1",
            "faults.schedule[0].line",
        ),
        (
            "kind = \"partition\"\nline = { y = nan }\nat = 1\nfor = 1",
            "faults.schedule[0].line",
        ),
        (
            "kind = \"partition\"\nrobots = [1]\nline = { y = 0 }\nat = 1\nfor = 1",
            "faults.schedule[0].robots",
        ),
        (
            "kind = \"mute\"\nrobots = [1]\nline = { y = 0 }\nat = 1\nfor = 1",
            "faults.schedule[0].line",
        ),
    ] {
        let f = parse(&format!("[[schedule]]\n{text}"));
        assert_eq!(f.check(4, 100).unwrap_err().field, key, "{text}");
    }
    assert!(toml::from_str::<FaultSchedule>("[[schedule]]\nkind = \"melt\"").is_err());
    assert!(toml::from_str::<FaultSchedule>("[[schedule]]\nkind = \"kill\"\nwhen = 3").is_err());
}

#[test]
fn a_sensor_freeze_is_a_radio_fault_of_its_robots_and_needs_a_span() {
    let f = parse("[[schedule]]\nkind = \"sensor-freeze\"\nrobots = [1, 3]\nat = 4\nfor = 2");
    assert!(f.check(4, 100).is_ok());
    assert!(f.expanded().is_empty(), "nothing for the fleet to do");
    let r = &f.radio(1, 4)[0];
    assert_eq!(
        (r.kind, &r.robots[..]),
        (RadioFaultKind::SensorFreeze, &[1, 3][..])
    );
    assert!(!r.active(4) && r.active(5) && r.active(6) && !r.active(7));
    for (bad, key) in [
        ("robots = [1]\nat = 4", "for"),
        ("robots = []\nat = 4\nfor = 2", "robots"),
        ("robots = [1]\nscale = 2\nat = 4\nfor = 2", "scale"),
    ] {
        let t = format!("[[schedule]]\nkind = \"sensor-freeze\"\n{bad}");
        assert_eq!(
            parse(&t).check(4, 100).unwrap_err().field,
            format!("faults.schedule[0].{key}")
        );
    }
}

#[test]
fn a_region_hits_the_live_robots_inside_it_bounds_included_and_bad_ones_name_robots() {
    let f = parse(
        "[[schedule]]\nkind = \"mute\"\nrobots = { region = { x = [0, 2], y = [-1, 1] } }\nat = 3\nfor = 2\n\
         [[schedule]]\nkind = \"kill\"\nrobots = { region = { x = [0, 2], y = [-1, 1] } }\nat = 3",
    );
    assert!(f.check(4, 100).is_ok(), "{:?}", f.check(4, 100));
    let region = Region {
        x: [0.0, 2.0],
        y: [-1.0, 1.0],
    };
    assert_eq!(f.expanded().kill[0].target, Target::Region(region));
    let mut r = f.radio(1, 4);
    assert!(r[0].robots.is_empty(), "no robots before its tick");
    let at = |x: f64, y: f64, alive: u8| RobotTruth {
        x,
        y,
        alive,
        ..RobotTruth::default()
    };
    // On the edge, inside but dead, outside, inside.
    let world = [
        at(2.0, -1.0, 1),
        at(1.0, 0.0, 0),
        at(2.1, 0.0, 1),
        at(0.5, 0.5, 1),
    ];
    radio_faults_at(&mut r, &[], 1, 2, || &world);
    assert!(r[0].robots.is_empty(), "only at its tick");
    radio_faults_at(&mut r, &[], 1, 3, || &world);
    assert_eq!(r[0].robots, [0, 3]);
    // The flag form round-trips.
    let k: KillSpec = "region(0..2,-1..1)@3".parse().unwrap();
    assert_eq!(k.target, Target::Region(region));
    assert_eq!(String::from(k.clone()).parse::<KillSpec>().unwrap(), k);
    for bad in [
        "x = [2, 0], y = [0, 1]",
        "x = [0, 0], y = [0, 1]",
        "x = [0, inf], y = [0, 1]",
        "x = [0, nan], y = [0, 1]",
    ] {
        let t = format!(
            "[[schedule]]\nkind = \"deaf\"\nrobots = {{ region = {{ {bad} }} }}\nat = 1\nfor = 1"
        );
        assert_eq!(
            parse(&t).check(4, 100).unwrap_err().field,
            "faults.schedule[0].robots",
            "{bad}"
        );
    }
    let p = "[[schedule]]\nkind = \"partition\"\nrobots = { region = { x = [0, 1], y = [0, 1] } }\nline = { x = 0 }\nat = 1\nfor = 1";
    assert_eq!(
        parse(p).check(4, 100).unwrap_err().field,
        "faults.schedule[0].robots"
    );
    for bad in [
        "region(1..0,0..1)@3",
        "region(0..1)@3",
        "region(0..x,0..1)@3",
    ] {
        assert!(bad.parse::<KillSpec>().is_err(), "{bad}");
    }
}

#[test]
fn chaos_kill_rate_is_the_first_kill_spec_and_chaos_lists_parse_from_toml() {
    let old = FaultSchedule {
        chaos_kill_rate: 0.25,
        ..FaultSchedule::default()
    };
    let new = parse("chaos = [\"kill:0.25\"]");
    assert_eq!(old.chaos_draws(), new.chaos_draws());
    let both = parse("chaos_kill_rate = 0.25\nchaos = [\"kill:0.1\", \"mute:0.5:4\"]");
    let d = both.chaos_draws();
    assert_eq!(d[0], old.chaos_draws()[0]);
    assert_ne!(d[0].salt, d[1].salt, "a second kill spec draws apart");
    assert_eq!(both.radio_chaos(), d[2..]);
    assert!(!both.is_empty());
    assert!(both.check(4, 100).is_ok());
    assert_eq!(
        parse("chaos = [\"deaf:0.1:200\"]")
            .check(4, 100)
            .unwrap_err()
            .field,
        "faults.chaos"
    );
}

#[test]
fn a_clock_step_names_robots_a_tick_and_a_jump_and_nothing_else() {
    let f = parse("[[schedule]]\nkind = \"clock-step\"\nrobots = [1, 3]\nat = 4\noffset_ms = -250");
    assert!(f.check(4, 100).is_ok());
    assert_eq!(f.clock_steps(1, 4), [(1, 4, -250.0), (3, 4, -250.0)]);
    assert!(f.radio(1, 4).is_empty() && f.expanded().kill.is_empty());
    for (bad, key) in [
        ("robots = [1]\nat = 4", "offset_ms"),
        ("robots = [1]\nat = 4\noffset_ms = 0", "offset_ms"),
        ("robots = [1]\nat = 4\noffset_ms = 5\nfor = 2", "for"),
        (
            "robots = { region = { x = [0, 1], y = [0, 1] } }\nat = 4\noffset_ms = 5",
            "robots",
        ),
    ] {
        let t = format!("[[schedule]]\nkind = \"clock-step\"\n{bad}");
        assert_eq!(
            parse(&t).check(4, 100).unwrap_err().field,
            format!("faults.schedule[0].{key}"),
            "{bad}"
        );
    }
    let m = "[[schedule]]\nkind = \"mute\"\nrobots = [1]\nat = 4\nfor = 1\noffset_ms = 5";
    assert_eq!(
        parse(m).check(4, 100).unwrap_err().field,
        "faults.schedule[0].offset_ms"
    );
}
