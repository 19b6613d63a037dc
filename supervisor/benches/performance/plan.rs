//! The suite's options (`--quick`, `--only` — parts `system`, `memory`, `floor`,
//! `startup`, `frames`, `python`, `hosts`, `record`, `trace`, and `scale` and `million`, which are not in the default run —, `--reps`,
//! `--no-build`, `--sizes`, `--shards-of`, and the smoke run) turned into what to measure.

use radio_medium::process::ports::{AUTO_ROBOTS_PER_WORKER, DIRECT_UP_TO};

/// Who holds the payload floor's ports of `n` children: `(direct_up_to, per_shard)` as
/// the medium decides (see `payload_floor::robots_per_shard`).
pub const AUTO_SHARDING: (u32, u32) = (DIRECT_UP_TO, AUTO_ROBOTS_PER_WORKER);

pub struct Plan {
    pub quick: bool,
    /// The CI smoke run (see `is_smoke` in `main.rs`): the quick plan, smaller, the
    /// test's profile.
    pub smoke: bool,
    /// `--no-build`: use the binaries already in target/release.
    pub no_build: bool,
    pub parts: Vec<String>,
    pub reps: usize,
    /// Fleet sizes measured over both transports.
    pub both: Vec<u32>,
    /// Fleet sizes measured in-process only, with a fixed step count (None: adaptive).
    pub inproc_only: Vec<(u32, Option<u64>)>,
    /// Seconds of ticking a part-1 run aims at.
    pub target_secs: f64,
    pub memory: Vec<u32>,
    /// Fleet sizes of part 6 (Python against Rust controllers).
    pub python: Vec<u32>,
    /// Steps of a part-6 throughput run.
    pub python_steps: u64,
    pub floor: Vec<u32>,
    pub floor_secs: f64,
    /// The payload floor's `(direct_up_to, per_shard)`: its parent holds the ports of up
    /// to `direct_up_to` children, shards of `per_shard` hold them above (as the medium
    /// and its port workers; the smoke run shards at its small N to run that path).
    pub sharding: (u32, u32),
    /// Part 4: sizes at which only the payload floor runs, with the sharding given (the smoke
    /// run's two-shard case).
    pub payload_only: Vec<(u32, (u32, u32))>,
    /// Fleet sizes of part 7 (`--only scale`: not in the default parts).
    pub scale: Vec<u32>,
    /// Fleet sizes of part 2b, fork against exec (with `scale` asked too, its sizes also).
    pub startup: Vec<u32>,
    pub frame_round_trips: usize,
    /// Fleet sizes of part 7 (one host against two).
    pub hosts: Vec<u32>,
    /// Steps of a part-7 run.
    pub hosts_steps: u64,
    /// Part 9: robots and steps of the in-process runs with and without `--record`.
    pub record: (u32, u64),
    /// Part 9: robots and steps of the matrix-model runs.
    pub matrix: Vec<(u32, u64)>,
    /// Part 10: fleet sizes of the kernel-floor comparison, its repetitions, the whole
    /// in-process runs (robots, steps), and the supervisor build to compare against.
    pub inproc_floor: Vec<u32>,
    pub inproc_reps: usize,
    pub inproc_ticks: Vec<(u32, u64)>,
    pub before: Option<std::path::PathBuf>,
    /// Part 11: robots and steps of the runs without and with `--trace`.
    pub trace: (u32, u64),
}

impl Plan {
    pub fn from_args(args: &[String], smoke: bool) -> Self {
        let quick = smoke
            || args.iter().any(|a| a == "--quick")
            || std::env::var("SWARM_BENCH_QUICK").is_ok_and(|v| !v.is_empty() && v != "0");
        let no_build = args.iter().any(|a| a == "--no-build");
        let value = |k: &str| {
            args.iter()
                .position(|a| a == k)
                .and_then(|i| args.get(i + 1))
                .cloned()
        };
        let parts = value("--only")
            .map(|v| v.split(',').map(str::to_string).collect())
            .unwrap_or_else(|| {
                [
                    "system", "startup", "memory", "floor", "frames", "python", "hosts", "record",
                    "trace",
                ]
                .map(String::from)
                .to_vec()
            });
        let reps = value("--reps")
            .and_then(|v| v.parse().ok())
            .unwrap_or(if quick { 1 } else { 3 });
        let sizes: Option<Vec<u32>> =
            value("--sizes").map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect());
        let mut plan = if smoke {
            // Every part once at one small N: it has to run, not to measure.
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps: 1,
                both: vec![8],
                inproc_only: vec![],
                target_secs: 0.2,
                memory: vec![8],
                python: vec![8],
                python_steps: 20,
                floor: vec![8],
                floor_secs: 0.2,
                sharding: AUTO_SHARDING,
                // Two shards (64 + 8 children): the sharded path at a smoke test's size.
                payload_only: vec![(72, (64, 64))],
                scale: vec![8],
                startup: vec![8],
                frame_round_trips: 400,
                hosts: vec![8],
                hosts_steps: 20,
                record: (8, 20),
                matrix: vec![(8, 20)],
                inproc_floor: vec![500],
                inproc_reps: 1,
                inproc_ticks: vec![(100, 5)],
                before: None,
                trace: (8, 20),
            }
        } else if quick {
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps,
                both: vec![8, 20],
                inproc_only: vec![],
                target_secs: 0.5,
                memory: vec![20, 100],
                python: vec![20],
                python_steps: 200,
                floor: vec![8, 20],
                floor_secs: 0.5,
                sharding: AUTO_SHARDING,
                payload_only: vec![],
                scale: vec![2_000],
                startup: vec![100],
                frame_round_trips: 3000,
                hosts: vec![40],
                hosts_steps: 200,
                record: (1000, 500),
                matrix: vec![(20, 2000), (200, 200)],
                inproc_floor: vec![10_000],
                inproc_reps: 3,
                inproc_ticks: vec![(10_000, 50)],
                before: None,
                trace: (100, 500),
            }
        } else {
            Self {
                quick,
                smoke,
                no_build,
                parts,
                reps,
                both: vec![8, 20, 100, 500, 1000],
                inproc_only: vec![(10_000, None), (100_000, Some(3))],
                target_secs: 3.0,
                memory: vec![20, 100, 1000],
                python: vec![20, 100],
                python_steps: 1000,
                floor: vec![8, 20, 100, 500, 1000],
                floor_secs: 2.0,
                sharding: AUTO_SHARDING,
                payload_only: vec![],
                scale: vec![10_000],
                startup: vec![1000],
                frame_round_trips: 20_000,
                hosts: vec![40, 200],
                hosts_steps: 500,
                record: (1000, 10_000),
                matrix: vec![(20, 20_000), (200, 2_000), (2000, 50)],
                inproc_floor: vec![10_000, 100_000],
                inproc_reps: 5,
                inproc_ticks: vec![(10_000, 300), (100_000, 30), (1_000_000, 4)],
                before: None,
                trace: (100, 2000),
            }
        };
        // `--shards-of K`: the payload floor in shards of K children above K (K a
        // multiple of 64), to compare with the direct parent at the same N.
        plan.before = value("--before").map(std::path::PathBuf::from);
        if let Some(k) = value("--shards-of").and_then(|v| v.parse().ok()) {
            plan.sharding = (k, k);
        }
        if let Some(n) = sizes {
            plan.both = n.clone();
            plan.inproc_only.clear();
            plan.memory = n.clone();
            plan.python = n.clone();
            plan.scale = n.clone();
            plan.startup = n.clone();
            plan.floor = n;
        }
        // `--only startup,scale`: the start-up of the biggest fleet by both paths too.
        if plan.wants("scale") && plan.wants("startup") {
            for &n in &plan.scale {
                if !plan.startup.contains(&n) {
                    plan.startup.push(n);
                }
            }
        }
        // `--only million`: one in-process run of 1,000,000 robots in part 1's table
        // (about 3 minutes here, most of it start-up), alone unless part 1 is asked too.
        if plan.wants("million") {
            if !plan.wants("system") {
                plan.both.clear();
                plan.inproc_only.clear();
                plan.parts.push("system".into());
                if value("--reps").is_none() {
                    plan.reps = 1;
                }
            }
            plan.inproc_only.push((1_000_000, Some(2)));
        }
        plan
    }

    pub fn wants(&self, part: &str) -> bool {
        self.parts.iter().any(|p| p == part)
    }
}
