use super::*;
use crate::observe::events::EventKind;
use crate::observe::output::InvalidCounts;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A synthetic run: robots going straight at 0.1 a tick, turning now and then,
/// changing state, a few dying.
#[allow(clippy::needless_update)] // SnapshotHeader may grow
pub(crate) fn synthetic(n: usize, ticks: u64, seed: u64) -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut t: Vec<RobotTruth> = (0..n)
        .map(|_| RobotTruth {
            x: rng.random_range(-10.0..10.0),
            y: rng.random_range(-10.0..10.0),
            heading: rng.random_range(0.0..std::f64::consts::TAU),
            state: 0,
            alive: 1,
            _pad: [0; 6],
        })
        .collect();
    let mut out = vec![];
    for tick in 0..ticks {
        let h = SnapshotHeader {
            tick,
            step_wall_ns: rng.random_range(1_000..100_000),
            published_at_ns: tick * 1_000_000,
            robots: n as u32,
            live: t.iter().filter(|r| r.alive == 1).count() as u32,
            deadline_misses: u32::from(rng.random_bool(0.01)),
            frames_sent: n as u32,
            actions_received: n as u32,
            last: u32::from(tick + 1 == ticks),
            aoi_p50_us: rng.random_range(0..300),
            aoi_p99_us: rng.random_range(300..3000),
            latency_p50_us: rng.random_range(0..300),
            latency_p99_us: rng.random_range(300..3000),
            dropped_frames: u32::from(rng.random_bool(0.1)),
            dropped_broadcasts: u32::from(rng.random_bool(0.1)),
            truncated_neighbours: u32::from(rng.random_bool(0.02)),
            invalid_samples: u32::from(rng.random_bool(0.02)),
            ..Default::default()
        };
        out.push((h, t.clone()));
        for r in &mut t {
            if r.alive == 0 {
                continue;
            }
            if rng.random_bool(0.0005) {
                r.alive = 0;
                continue;
            }
            if rng.random_bool(0.05) {
                r.heading = rng.random_range(0.0..std::f64::consts::TAU);
                r.state = rng.random_range(0..4);
            } else if rng.random_bool(0.05) {
                r.state = 0;
            }
            r.x += 0.1 * r.heading.cos();
            r.y += 0.1 * r.heading.sin();
        }
    }
    out
}

pub(crate) fn summary_for(s: &Scenario, ticks: u64) -> Summary {
    Summary {
        robots: s.robots,
        steps: s.steps,
        seed: s.seed,
        algorithm: s.algorithm.to_string(),
        transport: s.transport.to_string(),
        reason: crate::observe::output::Reason::Completed,
        detail: None,
        r#final: None,
        ticks_recorded: ticks,
        wall_seconds: 1.25,
        ticks_per_second: 1234.5,
        startup_seconds: 0.5,
        cpu: None,
        cpus: vec![],
        deadline_misses: 0,
        invalid_samples: InvalidCounts {
            action: 0,
            snapshot: 3,
            network: None,
            ..Default::default()
        },
        events: Default::default(),
        detection: None,
        recovery: vec![],
        scenario: s.clone(),
        hosts: vec![],
    }
}

pub(crate) fn event_at(tick: u64, i: u32) -> Event {
    Event {
        tick,
        wall_seconds: tick as f64 * 0.01,
        robot: Some(i),
        kind: EventKind::Kill,
        cause: "schedule".into(),
    }
}

/// Writes a synthetic recording (events after ticks 5 and 17) and returns its bytes
/// and the ticks.
pub(crate) type World = Vec<(SnapshotHeader, Vec<RobotTruth>)>;

pub(crate) fn sample(
    n: usize,
    ticks: u64,
    opts: RecordOptions,
    finish: bool,
) -> (Vec<u8>, Scenario, World) {
    let dir = tempdir("sample");
    let path = dir.join("r.swarm");
    let s = Scenario {
        robots: n as u32,
        steps: ticks.saturating_sub(1),
        seed: 42,
        ..Default::default()
    };
    let world = synthetic(n, ticks, 9);
    let mut rec = Recording::with_options(&path, &s, opts).unwrap();
    for (h, t) in &world {
        rec.tick(h, t).unwrap();
        if h.tick == 5 || h.tick == 17 {
            rec.event(&event_at(h.tick, 1)).unwrap();
        }
    }
    if finish {
        rec.finish(&summary_for(&s, ticks)).unwrap();
    } else {
        drop(rec);
    }
    let bytes = std::fs::read(&path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (bytes, s, world)
}

pub(crate) fn tempdir(name: &str) -> PathBuf {
    use std::sync::atomic::{AtomicU32, Ordering};
    static N: AtomicU32 = AtomicU32::new(0);
    let d = std::env::temp_dir().join(format!(
        "swarm-rec-{}-{name}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn same_truth(a: &[RobotTruth], b: &[RobotTruth]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.x.to_bits() == q.x.to_bits()
                && p.y.to_bits() == q.y.to_bits()
                && p.heading.to_bits() == q.heading.to_bits()
                && p.state == q.state
                && p.alive == q.alive
        })
}

#[test]
fn a_recording_reads_back_bit_for_bit_with_its_events_and_end() {
    for opts in [
        RecordOptions::default(),
        RecordOptions {
            compress: false,
            keyframe_interval: 1,
        },
        RecordOptions {
            compress: true,
            keyframe_interval: 7,
        },
    ] {
        let (bytes, s, world) = sample(30, 150, opts, true);
        let mut rd = Reader::new(&bytes[..]).unwrap();
        assert_eq!(rd.scenario(), &s);
        assert_eq!(rd.header().seed, 42);
        assert_eq!(rd.header().program_version, env!("CARGO_PKG_VERSION"));
        let (mut ticks, mut events) = (0usize, vec![]);
        while let Some(it) = rd.next_item().unwrap() {
            match it {
                Item::Tick(t) => {
                    let (h, truth) = &world[ticks];
                    assert_eq!(&t.header, h);
                    assert!(same_truth(&t.truth, truth), "tick {ticks}");
                    ticks += 1;
                }
                Item::Event(e) => {
                    assert_eq!(e.tick + 1, ticks as u64, "an event follows its tick");
                    events.push(e);
                }
                Item::End(end) => {
                    assert_eq!(end.reason, crate::observe::output::Reason::Completed);
                    assert_eq!(end.ticks_recorded, 150);
                    assert_eq!(end.invalid_snapshots, 3);
                }
            }
        }
        assert_eq!(ticks, 150);
        assert_eq!(events, vec![event_at(5, 1), event_at(17, 1)]);
        let sc = scan(&bytes[..]).unwrap();
        assert!(sc.complete(), "{:?}", sc.problem);
        assert_eq!(sc.ticks(), 150);
        assert_eq!(sc.good_bytes, bytes.len() as u64);
    }
}

#[test]
fn every_snapshot_header_field_is_recorded() {
    // The tick plus the counters: 3 u64 and the rest u32. If this fails, a field was
    // added to SnapshotHeader: give it a new tag in `counters!` and update the count.
    let u64s = 3;
    assert_eq!(
        std::mem::size_of::<SnapshotHeader>(),
        8 * u64s + 4 * (COUNTERS.len() + 1 - u64s),
        "SnapshotHeader changed: record the new field in record.rs `counters!`"
    );
    let mut tags: Vec<u8> = COUNTERS.iter().map(|c| c.0).collect();
    tags.sort_unstable();
    tags.dedup();
    assert_eq!(tags.len(), COUNTERS.len(), "tags are unique");
}

#[test]
fn odd_values_survive_the_deltas() {
    let dir = tempdir("odd");
    let path = dir.join("r.swarm");
    let s = Scenario::default();
    let vals = [
        0.0,
        -0.0,
        f64::MAX,
        -f64::MAX,
        f64::MIN_POSITIVE,
        1e-310,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1.0,
    ];
    let mut world = vec![];
    for tick in 0..20u64 {
        let truth: Vec<RobotTruth> = (0..vals.len())
            .map(|i| RobotTruth {
                x: vals[(i + tick as usize) % vals.len()],
                y: vals[(i * 3 + tick as usize) % vals.len()],
                heading: vals[(i * 7 + 2 * tick as usize) % vals.len()],
                state: (i + tick as usize) as u8,
                alive: (i % 2) as u8,
                _pad: [0; 6],
            })
            .collect();
        world.push((
            SnapshotHeader {
                tick,
                ..Default::default()
            },
            truth,
        ));
    }
    // The fleet size changes too (a key frame is forced).
    world.push((
        SnapshotHeader {
            tick: 20,
            ..Default::default()
        },
        world[3].1[..4].to_vec(),
    ));
    let mut rec = Recording::create(&path, &s).unwrap();
    for (h, t) in &world {
        rec.tick(h, t).unwrap();
    }
    assert!(
        rec.tick(
            &SnapshotHeader {
                tick: 30,
                ..Default::default()
            },
            &[]
        )
        .is_err(),
        "a tick out of order is refused"
    );
    drop(rec);
    assert!(
        Recording::create(&path, &s).is_err(),
        "an existing file is not overwritten"
    );
    let bytes = std::fs::read(&path).unwrap();
    let mut rd = Reader::new(&bytes[..]).unwrap();
    let mut i = 0;
    while let Some(Item::Tick(t)) = rd.next_item().unwrap() {
        assert!(same_truth(&t.truth, &world[i].1), "tick {i}");
        i += 1;
    }
    assert_eq!(i, world.len());
    assert!(rd.end().is_none());
    let _ = std::fs::remove_dir_all(&dir);
}

/// (end offset, tick) of every tick frame, and the header's length.
pub(crate) fn tick_ends(bytes: &[u8]) -> (u64, Vec<(u64, u64)>) {
    let mut rd = Reader::new(bytes).unwrap();
    let start = rd.offset();
    let mut ends = vec![];
    while let Some(it) = rd.next_item().unwrap() {
        if let Item::Tick(t) = it {
            ends.push((rd.offset(), t.header.tick));
        }
    }
    (start, ends)
}

pub(crate) fn expected_last(ends: &[(u64, u64)], cut: u64) -> Option<u64> {
    ends.iter()
        .take_while(|(e, _)| *e <= cut)
        .last()
        .map(|&(_, t)| t)
}

#[test]
fn a_recording_cut_anywhere_reads_up_to_its_last_complete_tick() {
    let (bytes, _, _) = sample(6, 80, RecordOptions::default(), true);
    let (start, ends) = tick_ends(&bytes);
    for cut in 0..bytes.len() as u64 {
        let part = &bytes[..cut as usize];
        match scan(part) {
            Err(e) => {
                assert!(cut < start, "cut {cut}: {e}");
                assert_eq!(e.last_tick, None);
                assert!(e.to_string().contains("no tick is readable"), "{e}");
            }
            Ok(sc) => {
                assert!(cut >= start);
                assert!(!sc.complete(), "cut {cut}");
                let want = expected_last(&ends, cut);
                assert_eq!(sc.last_tick, want, "cut {cut}");
                let text = sc.problem_text().unwrap();
                match want {
                    Some(t) => assert!(
                        text.contains(&format!("readable up to tick {t} ")),
                        "{text}"
                    ),
                    None => assert!(text.contains("no tick"), "{text}"),
                }
                if let Some(p) = &sc.problem {
                    assert_eq!(p.damage, Damage::Torn, "cut {cut}: {p}");
                }
            }
        }
    }
    assert!(scan(&bytes[..]).unwrap().complete());
}

#[test]
fn bytes_after_the_end_record_are_reported_not_dropped() {
    let (mut bytes, _, _) = sample(5, 40, RecordOptions::default(), true);
    assert!(scan(&bytes[..]).unwrap().complete());
    bytes.extend_from_slice(b"appended");
    let sc = scan(&bytes[..]).unwrap();
    assert!(!sc.complete());
    assert_eq!(sc.trailing, 8);
    let text = sc.problem_text().unwrap();
    assert!(text.contains("8 bytes follow the end record"), "{text}");
    assert!(text.contains("readable up to tick 39"), "{text}");
}

#[test]
fn a_flipped_byte_anywhere_is_detected_and_the_ticks_before_it_stay_readable() {
    let (bytes, _, _) = sample(5, 40, RecordOptions::default(), true);
    let (start, ends) = tick_ends(&bytes);
    // Frame starts: the header end and every frame end.
    let mut rd = Reader::new(&bytes[..]).unwrap();
    let mut starts = vec![rd.offset()];
    while rd.next_item().unwrap().is_some() {
        starts.push(rd.offset());
    }
    for pos in 0..bytes.len() {
        for flip in [0x01u8, 0x80, 0xff] {
            let mut b = bytes.clone();
            b[pos] ^= flip;
            match scan(&b[..]) {
                Err(e) => assert!((pos as u64) < start, "byte {pos}: {e}"),
                Ok(sc) => {
                    assert!(
                        pos as u64 >= start,
                        "byte {pos} in the header went unnoticed"
                    );
                    let frame_start = *starts.iter().rfind(|&&s| s <= pos as u64).unwrap();
                    let p = sc
                        .problem
                        .as_ref()
                        .unwrap_or_else(|| panic!("byte {pos} ^ {flip:#x} went unnoticed"));
                    assert_eq!(p.offset, frame_start, "byte {pos}");
                    assert_eq!(
                        sc.last_tick,
                        expected_last(&ends, frame_start),
                        "byte {pos}"
                    );
                }
            }
        }
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]
    #[test]
    fn any_bytes_never_panic(data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..4000), magic in proptest::prelude::any::<bool>()) {
        let mut b = if magic { bytes_prefix() } else { vec![] };
        b.extend_from_slice(&data);
        let _ = scan(&b[..]);
    }

    #[test]
    fn mutated_recordings_never_panic(edits in proptest::collection::vec((0usize..100_000, proptest::prelude::any::<u8>()), 1..8), cut in 0usize..100_000) {
        let base = sample_bytes();
        let mut b = base.to_vec();
        for (p, v) in edits {
            let i = p % b.len();
            b[i] = v;
        }
        b.truncate(cut % (b.len() + 1));
        if let Ok(sc) = scan(&b[..]) {
            let _ = sc.problem_text();
        }
    }
}

fn sample_bytes() -> &'static [u8] {
    static B: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    B.get_or_init(|| sample(7, 70, RecordOptions::default(), true).0)
}

/// A valid prefix and header followed by frames (so random data reaches the frame code).
fn bytes_prefix() -> Vec<u8> {
    let b = sample_bytes();
    let (start, _) = tick_ends(b);
    b[..start as usize].to_vec()
}
