use super::*;
use crate::delay::{Dropped, TickDelay};
use shared::wire::RobotState;

fn truth(x: f64, y: f64, heading: f64) -> RobotTruth {
    RobotTruth {
        x,
        y,
        heading,
        state: 0,
        alive: 1,
        _pad: [0; 6],
    }
}

fn params(noise: Noise) -> MediumParams {
    MediumParams {
        robots: 4,
        radius: 1.0,
        step_length: 0.1,
        noise,
        seed: 7,
        grid: false,
        loss: RadioLoss::default(),
        radio_faults: vec![],
        delay: None,
        radio_chaos: vec![],
    }
}

#[test]
fn a_frame_holds_exactly_the_robots_within_the_radius_nearest_first() {
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(1.0, 0.0, 0.0),
        truth(0.0, 0.5, 0.0),
        truth(0.0, -1.0001, 0.0),
    ];
    let mut m = Medium::new(params(Noise::None), world);
    let mut f = Frame::empty(0, 0);
    m.sense_into(3, 0, &mut f);
    let ids: Vec<u32> = f.neighbours().iter().map(|n| n.id).collect();
    assert_eq!(
        ids,
        vec![2, 1],
        "robot 3 is just outside r; robot at exactly r is in"
    );
    assert_eq!(f.neighbours()[0].range, 0.5);
    assert_eq!((f.tick, f.robot, f.compass), (3, 0, 0.0));
}

#[test]
fn broadcasts_reach_only_robots_that_sense_the_sender_and_dead_robots_are_silent() {
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(0.5, 0.0, 0.0),
        truth(3.0, 0.0, 0.0),
        truth(3.5, 0.0, 0.0),
    ];
    let mut m = Medium::new(params(Noise::None), world);
    let actions: Vec<Option<Action>> = (0..4)
        .map(|i| Some(Action::new(i, 0, 0.0, RobotState::Forward)))
        .collect();
    m.step(&actions);
    let mut f = Frame::empty(0, 1);
    m.sense_into(1, 0, &mut f);
    assert_eq!(
        f.broadcasts().iter().map(|b| b.sender).collect::<Vec<_>>(),
        vec![1]
    );
    m.kill(1);
    m.sense_into(1, 0, &mut f);
    assert_eq!(f.neighbour_count, 0);
    assert_eq!(f.broadcast_count, 0);
    let before = m.world().robots[1];
    m.step(&actions);
    assert_eq!(m.world().robots[1], before, "a dead robot does not move");
}

#[test]
fn a_recalled_frame_equals_the_one_sensed_the_tick_before_even_after_a_kill() {
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(0.5, 0.0, 1.0),
        truth(0.0, 0.6, 2.0),
        truth(3.0, 0.0, 0.0),
    ];
    let mut m = Medium::new(params(Noise::Thesis { percent: 10.0 }), world);
    let actions: Vec<Option<Action>> = (0..4)
        .map(|i| {
            let mut a = Action::new(i, 0, 0.5, RobotState::Forward);
            a.broadcast.heading = f64::from(i);
            Some(a)
        })
        .collect();
    m.step(&actions);
    let mut sensed = Frame::empty(0, 0);
    m.sense_into(1, 0, &mut sensed);
    assert_eq!((sensed.neighbour_count, sensed.broadcast_count), (2, 2));
    m.kill(1);
    m.step(&actions);
    let mut recalled = Frame::empty(0, 0);
    m.recall_into(1, 0, sensed.compass, sensed.neighbours(), &mut recalled);
    assert_eq!(recalled, sensed);
    let mut now = Frame::empty(0, 0);
    m.sense_into(2, 0, &mut now);
    assert_eq!(
        now.neighbours().iter().map(|n| n.id).collect::<Vec<_>>(),
        vec![2]
    );
    assert_eq!(
        now.broadcasts()
            .iter()
            .map(|b| b.sender)
            .collect::<Vec<_>>(),
        vec![2]
    );
}

/// Robots at `pts`, each with a broadcast in flight; what each hears at tick 1
/// (senders, per receiver) under `faults`, checked against the frame and the recall.
fn hearing(pts: &[(f64, f64)], faults: Vec<RadioFault>, tick: u64) -> Vec<Vec<u32>> {
    let n = pts.len() as u32;
    let world: Vec<RobotTruth> = pts.iter().map(|&(x, y)| truth(x, y, 0.0)).collect();
    let mut m = Medium::new(
        MediumParams {
            robots: n,
            radius: 10.0,
            step_length: 0.0,
            radio_faults: faults,
            ..params(Noise::None)
        },
        world,
    );
    let actions: Vec<Option<Action>> = (0..n)
        .map(|i| Some(Action::new(i, 0, 0.0, RobotState::Forward)))
        .collect();
    m.step(&actions);
    let heard: Vec<(Frame, Vec<u32>)> = (0..n)
        .map(|id| {
            let mut f = Frame::empty(0, 0);
            m.sense_into(tick, id, &mut f);
            assert_eq!(f.neighbour_count, n - 1, "faults never hide a neighbour");
            let direct: Vec<u32> = f
                .neighbours()
                .iter()
                .filter_map(|b| m.heard(tick, id, b.id).map(|b| b.sender))
                .collect();
            let framed: Vec<u32> = f.broadcasts().iter().map(|b| b.sender).collect();
            assert_eq!(direct, framed);
            let mut s = framed;
            s.sort_unstable();
            (f, s)
        })
        .collect();
    m.step(&actions);
    for (id, (f, _)) in heard.iter().enumerate() {
        let mut r = Frame::empty(0, 0);
        m.recall_into(tick, id as u32, f.compass, f.neighbours(), &mut r);
        assert_eq!(&r, f, "a recalled frame lost what its tick lost");
    }
    heard.into_iter().map(|(_, s)| s).collect()
}

fn radio(kind: RadioFaultKind, robots: Vec<u32>, line: Option<Line>) -> RadioFault {
    RadioFault {
        kind,
        robots,
        line,
        bias: None,
        region: None,
        chaos: false,
        at: 0,
        r#for: 1,
    }
}

#[test]
fn a_deaf_robot_hears_nothing_and_a_mute_one_is_heard_by_no_one() {
    let pts = [(0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)];
    let all = |except: u32| -> Vec<u32> { (0..4).filter(|&i| i != except).collect() };
    let deaf = hearing(&pts, vec![radio(RadioFaultKind::Deaf, vec![1], None)], 1);
    assert_eq!(deaf, [vec![1, 2, 3], vec![], vec![0, 1, 3], vec![0, 1, 2]]);
    let mute = hearing(&pts, vec![radio(RadioFaultKind::Mute, vec![2], None)], 1);
    assert_eq!(mute, [vec![1, 3], vec![0, 3], all(2), vec![0, 1]]);
    // Outside its span a fault does nothing.
    let after = hearing(&pts, vec![radio(RadioFaultKind::Mute, vec![2], None)], 2);
    assert_eq!(after, (0..4).map(all).collect::<Vec<_>>());
}

#[test]
fn a_biased_robot_measures_scaled_and_offset_ranges_and_others_do_not() {
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(1.0, 0.0, 0.0),
        truth(2.5, 0.0, 0.0),
    ];
    let bias = RadioFault {
        bias: Some(shared::faults::Bias {
            scale: 2.0,
            offset: 0.25,
        }),
        ..radio(RadioFaultKind::SensorBias, vec![0], None)
    };
    let m = Medium::new(
        MediumParams {
            robots: 3,
            radius: 3.0,
            radio_faults: vec![bias],
            ..params(Noise::None)
        },
        world,
    );
    let ranges = |tick: u64, id: u32| -> Vec<(u32, f64)> {
        let mut f = Frame::empty(0, 0);
        let mut m = Medium::new(m.params().clone(), m.world().robots.clone());
        m.sense_into(tick, id, &mut f);
        f.neighbours().iter().map(|n| (n.id, n.range)).collect()
    };
    // 1 × 2 + 0.25 = 2.25 is within r = 3; 2.5 × 2 + 0.25 = 5.25 is not.
    assert_eq!(ranges(1, 0), [(1, 2.25)]);
    assert_eq!(ranges(1, 1), [(0, 1.0), (2, 1.5)]);
    assert_eq!(ranges(2, 0), [(1, 1.0), (2, 2.5)], "outside its span");
}

#[test]
fn a_partition_cuts_exactly_the_links_that_cross_its_line() {
    // Two on each side of x = 1, one of them on the line (the far side), and a
    // horizontal line that cuts nothing here.
    let pts = [(0.0, 0.0), (0.5, 1.0), (1.0, 0.0), (2.0, 1.0)];
    let x = hearing(
        &pts,
        vec![radio(RadioFaultKind::Partition, vec![], Some(Line::X(1.0)))],
        1,
    );
    assert_eq!(x, [vec![1], vec![0], vec![3], vec![2]]);
    let y = hearing(
        &pts,
        vec![radio(RadioFaultKind::Partition, vec![], Some(Line::Y(0.5)))],
        1,
    );
    assert_eq!(y, [vec![2], vec![3], vec![0], vec![1]]);
    let none = hearing(
        &pts,
        vec![radio(
            RadioFaultKind::Partition,
            vec![],
            Some(Line::Y(-5.0)),
        )],
        1,
    );
    assert!(none.iter().all(|h| h.len() == 3));
}

#[test]
fn a_lossy_link_drops_broadcasts_not_neighbours_and_a_recalled_frame_lost_the_same() {
    // Robot 0 with 20 neighbours in range, a broadcast in flight from each.
    let world: Vec<RobotTruth> = (0..21)
        .map(|i| truth(0.04 * f64::from(i), 0.01 * f64::from(i % 3), 0.0))
        .collect();
    let lossy = |loss: &str| MediumParams {
        robots: 21,
        loss: loss.parse().unwrap(),
        ..params(Noise::None)
    };
    let actions: Vec<Option<Action>> = (0..21)
        .map(|i| Some(Action::new(i, 0, 0.0, RobotState::Forward)))
        .collect();
    let heard = |loss: &str, ticks: u64| {
        let mut m = Medium::new(lossy(loss), world.clone());
        let (mut kept, mut offered) = (0, 0);
        for t in 1..=ticks {
            m.step(&actions);
            let mut f = Frame::empty(0, 0);
            m.sense_into(t, 0, &mut f);
            assert_eq!(f.neighbour_count, 20, "loss never hides a neighbour");
            // What the engine reads in place is what the frame holds.
            let direct: Vec<u32> = f
                .neighbours()
                .iter()
                .filter_map(|n| m.heard(t, 0, n.id).map(|b| b.sender))
                .collect();
            let framed: Vec<u32> = f.broadcasts().iter().map(|b| b.sender).collect();
            assert_eq!(direct, framed);
            let before = f;
            m.step(&actions);
            let mut recalled = Frame::empty(0, 0);
            m.recall_into(t, 0, before.compass, before.neighbours(), &mut recalled);
            assert_eq!(recalled, before, "a recalled frame lost what its tick lost");
            kept += f.broadcast_count;
            offered += 20;
        }
        (kept, offered)
    };
    assert_eq!(heard("0", 3), (60, 60));
    assert_eq!(heard("1", 3).0, 0);
    let (kept, offered) = heard("distance:0,1", 20);
    assert!(kept > 0 && kept < offered, "{kept} of {offered}");
    let (kept, offered) = heard("ge:0.2,0.2,0,1", 20);
    assert!(kept > 0 && kept < offered, "{kept} of {offered}");
}

#[test]
fn noisy_ranges_can_hide_a_robot_in_range_and_reveal_one_outside() {
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(0.9, 0.0, 0.0),
        truth(-1.1, 0.0, 0.0),
    ];
    let mut m = Medium::new(
        MediumParams {
            robots: 3,
            ..params(Noise::Thesis { percent: 25.0 })
        },
        world,
    );
    let (mut saw_far, mut missed_near) = (false, false);
    let mut f = Frame::empty(0, 0);
    for t in 0..200 {
        m.sense_into(t, 0, &mut f);
        let ids: Vec<u32> = f.neighbours().iter().map(|n| n.id).collect();
        saw_far |= ids.contains(&2);
        missed_near |= !ids.contains(&1);
        assert!(f.neighbours().iter().all(|n| n.range <= 1.0));
    }
    assert!(saw_far && missed_near);
}

#[test]
fn grid_moves_are_exact_and_continuous_moves_follow_the_heading() {
    let mut g = Medium::new(
        MediumParams {
            grid: true,
            robots: 1,
            ..params(Noise::None)
        },
        vec![truth(0.0, 0.0, 0.0)],
    );
    g.step(&[Some(Action::new(
        0,
        0,
        GridDirection::North.heading(),
        RobotState::Forward,
    ))]);
    assert_eq!((g.world().robots[0].x, g.world().robots[0].y), (0.0, 0.1));
    let mut c = Medium::new(
        MediumParams {
            robots: 1,
            ..params(Noise::None)
        },
        vec![truth(0.0, 0.0, 0.0)],
    );
    c.step(&[Some(Action::new(
        0,
        0,
        std::f64::consts::FRAC_PI_4,
        RobotState::Forward,
    ))]);
    let r = c.world().robots[0];
    assert!((r.x - 0.1 * 0.5f64.sqrt()).abs() < 1e-15 && (r.y - r.x).abs() < 1e-15);
    c.step(&[None]);
    assert_eq!(
        c.world().robots[0].heading,
        std::f64::consts::FRAC_PI_4,
        "a missed action keeps the heading"
    );
}

#[test]
fn nearness_keys_order_as_total_cmp_then_id_and_give_back_range_and_id() {
    let ranges = [
        -f64::INFINITY,
        -1.0,
        -0.0,
        0.0,
        5e-324,
        f64::MIN_POSITIVE,
        0.3,
        0.30000000000000004,
        1.0,
        f64::MAX,
        f64::INFINITY,
        f64::NAN,
    ];
    let ids = [0, 1, 7, u32::MAX];
    let all: Vec<(f64, u32)> = ranges
        .iter()
        .flat_map(|&r| ids.iter().map(move |&i| (r, i)))
        .collect();
    for &(ra, ia) in &all {
        let key = nearness(ra, ia);
        let (r, i) = range_and_id(key);
        assert_eq!((r.to_bits(), i), (ra.to_bits(), ia));
        for &(rb, ib) in &all {
            assert_eq!(
                key.cmp(&nearness(rb, ib)),
                ra.total_cmp(&rb).then(ia.cmp(&ib)),
                "({ra}, {ia}) against ({rb}, {ib})"
            );
        }
    }
}

#[test]
fn a_crowded_frame_keeps_the_nearest_and_counts_the_rest() {
    let n = MAX_NEIGHBOURS + 5;
    let world: Vec<RobotTruth> = (0..=n).map(|i| truth(i as f64 * 0.01, 0.0, 0.0)).collect();
    let mut m = Medium::new(
        MediumParams {
            robots: n as u32 + 1,
            ..params(Noise::None)
        },
        world,
    );
    let mut f = Frame::empty(0, 0);
    let s = m.sense_into(0, 0, &mut f);
    assert_eq!(f.neighbour_count as usize, MAX_NEIGHBOURS);
    assert_eq!(s.truncated, 5);
    assert_eq!(f.neighbours().last().unwrap().id, MAX_NEIGHBOURS as u32);
}

#[test]
fn a_standing_robot_turns_but_takes_no_step() {
    let mut m = Medium::new(
        params(Noise::None),
        vec![truth(0.0, 0.0, 0.0), truth(0.5, 0.0, 0.0)],
    );
    let mut stand = Action::new(0, 0, 1.0, RobotState::Forward);
    stand.stand = 1;
    m.step(&[
        Some(stand),
        Some(Action::new(1, 0, 0.0, RobotState::Forward)),
    ]);
    let r = &m.world().robots;
    assert_eq!((r[0].x, r[0].y, r[0].heading), (0.0, 0.0, 1.0));
    assert!(r[1].x > 0.5, "the other robot steps");
    m.step(&[None, None]);
    assert_eq!(m.world().robots[0].x, 0.0, "no new action: it still stands");
    m.step(&[Some(Action::new(0, 2, 0.0, RobotState::Forward)), None]);
    assert!(
        m.world().robots[0].x > 0.0,
        "a stepping action moves it again"
    );
}

#[test]
fn a_held_broadcast_arrives_after_its_sender_died_and_is_dropped_for_a_dead_receiver() {
    // Fixed 30 ms at 50 Hz: held ⌈1.5⌉ = 2 ticks.
    let p = MediumParams {
        robots: 3,
        delay: TickDelay::new("30".parse().unwrap(), 50.0),
        ..params(Noise::None)
    };
    let world = vec![
        truth(0.0, 0.0, 0.0),
        truth(0.3, 0.0, 0.0),
        truth(0.0, 0.2, 0.0),
    ];
    let mut m = Medium::new(p, world);
    let all: Vec<Option<Action>> = (0..3)
        .map(|i| Some(Action::new(i, 0, 0.0, RobotState::Forward)))
        .collect();
    m.step(&all);
    let senders = |m: &Medium, t: u64, id: u32| {
        let mut f = Frame::empty(0, 0);
        m.sense_with(t, id, &mut f, &mut SenseScratch::default());
        f.broadcasts().iter().map(|b| b.sender).collect::<Vec<_>>()
    };
    m.offer(1);
    assert_eq!(
        senders(&m, 1, 0),
        Vec::<u32>::new(),
        "held, not heard at once"
    );
    assert_eq!(m.held(), 6, "each of the 3 heard by the 2 others");
    m.kill(1);
    m.step(&[None, None, None]);
    m.offer(2);
    assert_eq!(senders(&m, 2, 0), Vec::<u32>::new());
    m.kill(2);
    m.step(&[None, None, None]);
    m.offer(3);
    // Robot 1 died at tick 1 and is sensed by no one: its broadcast arrives anyway, in
    // the order offered (nearest first).
    assert_eq!(senders(&m, 3, 0), vec![2, 1]);
    let lost: Vec<(u32, u32, Dropped)> = m
        .dropped_held()
        .iter()
        .map(|(h, d)| (h.sender, h.receiver, *d))
        .collect();
    assert_eq!(
        lost,
        [
            (0, 1, Dropped::Dead),
            (2, 1, Dropped::Dead),
            (0, 2, Dropped::Dead),
            (1, 2, Dropped::Dead)
        ]
    );
    assert_eq!(m.held_lost_to_dead(), 4);
    assert_eq!(m.held(), 0);
    // The frame rebuilt at the next tick (its arrivals decided) holds them too.
    let mut f = Frame::empty(0, 0);
    m.sense_with(3, 0, &mut f, &mut SenseScratch::default());
    m.step(&[None, None, None]);
    m.offer(4);
    let mut r = Frame::empty(0, 0);
    m.recall_into(3, 0, f.compass, f.neighbours(), &mut r);
    assert_eq!(r.broadcasts(), f.broadcasts());
}
