//! The `supervisor run` command line: every flag of a run, and how it is laid over a
//! [`Scenario`](shared::scenario::Scenario). Every flag can also be set in the scenario
//! TOML under the same name with underscores; flags override the file.

use clap::{Args, ValueEnum};
use shared::faults::{KillSpec, PauseSpec};
use shared::scenario::{Affinity, Algorithm, ControlInput, Delay, Noise, Timing, Transport};
use shared::scenario::{FollowHeading, FollowPriority, FollowTiming, LoneTurn};
use std::path::PathBuf;

/// `on` or `off`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Switch {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

impl Switch {
    /// Whether it is `on`.
    pub fn on(self) -> bool {
        self == Switch::On
    }
}

/// `supervisor run` flags.
#[derive(Args, Debug, Default)]
pub struct RunArgs {
    /// Scenario file (TOML); flags override its fields.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Number of robots [default: 20].
    #[arg(long, value_name = "N")]
    pub robots: Option<u32>,
    /// Steps to run; ticks 0..=T are recorded [default: 500].
    #[arg(long, value_name = "T")]
    pub steps: Option<u64>,
    /// Run seed [default: 1].
    #[arg(long, value_name = "S")]
    pub seed: Option<u64>,
    /// Controller: alpha (grid alpha; alias alpha-grid), alpha-continuous, beta, improved [default: improved].
    #[arg(long, value_name = "NAME", value_parser = clap::builder::ValueParser::new(parse_from_str::<Algorithm>))]
    pub algorithm: Option<Algorithm>,
    /// α, the neighbours a robot must keep [default: 1; 1..robots-1].
    #[arg(long, value_name = "A")]
    pub alpha: Option<u32>,
    /// β, shared connections the beta algorithm keeps [default: 1].
    #[arg(long, value_name = "B")]
    pub beta: Option<u32>,
    /// Connectivity radius r [default: 1.0].
    #[arg(long, value_name = "R")]
    pub radius: Option<f64>,
    /// Step length d per tick [default: 0.1].
    #[arg(long, value_name = "D")]
    pub step_length: Option<f64>,
    /// Range noise: none, thesis:P (±P % with random sign), gaussian:SIGMA [default: none].
    #[arg(long, value_name = "MODEL", value_parser = clap::builder::ValueParser::new(parse_from_str::<Noise>))]
    pub noise: Option<Noise>,
    /// Avoidance radius r_a [default: 0.2; less than r].
    #[arg(long, value_name = "RA")]
    pub avoid_radius: Option<f64>,
    /// Inner radius of the bridge-avoidance annulus [default: 0.8; less than r].
    #[arg(long, value_name = "RB")]
    pub bridge_inner_radius: Option<f64>,
    /// Collision-avoidance layer [default: on].
    #[arg(long, value_name = "on|off")]
    pub collision_avoidance: Option<Switch>,
    /// Bridge-avoidance layer (improved) [default: on].
    #[arg(long, value_name = "on|off")]
    pub bridge_avoidance: Option<Switch>,
    /// Improved, Follow (§5.3): the heading a follower adopts, exact (the leader's broadcast heading) or bom (its BOM orientation sector, ±11.25°) [default: exact].
    #[arg(long, value_name = "exact|bom", value_parser = clap::builder::ValueParser::new(parse_from_str::<FollowHeading>))]
    pub follow_heading: Option<FollowHeading>,
    /// Improved, Follow: when a follower knows it is in a bridge robot's annulus, sensed (its own ranges this tick) or signal (the leader's flag, a tick late) [default: sensed].
    #[arg(long, value_name = "sensed|signal", value_parser = clap::builder::ValueParser::new(parse_from_str::<FollowTiming>))]
    pub follow_timing: Option<FollowTiming>,
    /// Improved, Follow: priority along chains (highest root) or within a pair (highest id) [default: chain].
    #[arg(long, value_name = "chain|pair", value_parser = clap::builder::ValueParser::new(parse_from_str::<FollowPriority>))]
    pub follow_priority: Option<FollowPriority>,
    /// Improved: the density turn of a lost robot that senses no one, keep (no turn) or uturn (180°) [default: keep].
    #[arg(long, value_name = "keep|uturn", value_parser = clap::builder::ValueParser::new(parse_from_str::<LoneTurn>))]
    pub lone_turn: Option<LoneTurn>,
    /// Control input HEADING@TICK, heading in degrees (East 0, North 90) or N/S/E/W [default: none].
    #[arg(long, value_name = "HEADING@TICK", value_parser = clap::builder::ValueParser::new(parse_from_str::<ControlInput>))]
    pub control: Option<ControlInput>,
    /// Transport: iceoryx2 (one process per robot), inproc (one process), matrix (grid alpha's matrix model) [default: iceoryx2].
    #[arg(long, value_name = "NAME", value_parser = clap::builder::ValueParser::new(parse_from_str::<Transport>))]
    pub transport: Option<Transport>,
    /// CPUs of the medium and robots: auto (one CPU for lockstep fleets up to 64), single, spread [default: auto].
    #[arg(long, value_name = "MODE", value_parser = clap::builder::ValueParser::new(parse_from_str::<Affinity>))]
    pub affinity: Option<Affinity>,
    /// Lockstep deadline for a robot's action, ms [default: 2000].
    #[arg(long, value_name = "MS")]
    pub deadline_ms: Option<u64>,
    /// Timing mode: lockstep (deterministic) or async (free-running robots, real-time medium) [default: lockstep].
    #[arg(long, value_name = "MODE", value_parser = clap::builder::ValueParser::new(parse_from_str::<Timing>))]
    pub timing: Option<Timing>,
    /// Async: physics steps per run-clock second [default: 50].
    #[arg(long, value_name = "HZ")]
    pub physics_hz: Option<f64>,
    /// Async: run clock / wall clock, > 1 runs faster than real time [default: 1].
    #[arg(long, value_name = "X")]
    pub time_scale: Option<f64>,
    /// Async: frames per robot per run-clock second [default: 50].
    #[arg(long, value_name = "HZ")]
    pub sense_hz: Option<f64>,
    /// Async: each robot's control-loop rate [default: 50].
    #[arg(long, value_name = "HZ")]
    pub control_hz: Option<f64>,
    /// Async: control-period jitter as a fraction of the period, 0..1 [default: 0].
    #[arg(long, value_name = "FRACTION")]
    pub jitter: Option<f64>,
    /// Async: largest per-robot clock drift, ppm (each robot draws its own, seeded) [default: 0].
    #[arg(long, value_name = "PPM")]
    pub drift: Option<f64>,
    /// Async: delay of broadcasts and frames, FIXED[+RANDOM] ms [default: 0].
    #[arg(long, value_name = "MS[+MS]", value_parser = clap::builder::ValueParser::new(parse_from_str::<Delay>))]
    pub radio_delay: Option<Delay>,
    /// Async: probability a broadcast or frame is lost, 0..1 [default: 0].
    #[arg(long, value_name = "P")]
    pub radio_loss: Option<f64>,
    /// Async: a robot silent this long (run-clock ms) is declared dead [default: 2000].
    #[arg(long, value_name = "MS")]
    pub liveness_ms: Option<f64>,
    /// Lockstep: shortest wall time of a tick, ms (0 = as fast as possible) [default: 0].
    #[arg(long, value_name = "MS")]
    pub tick_period_ms: Option<u64>,
    /// Kill robots: ID[,ID...]@TICK, #N@TICK (N random live robots) or P%@TICK; repeatable.
    #[arg(long, value_name = "TARGET@TICK", value_parser = clap::builder::ValueParser::new(parse_from_str::<KillSpec>))]
    pub kill: Vec<KillSpec>,
    /// Pause robots (SIGSTOP, then SIGCONT): TARGET@TICK+DURATION, e.g. 7@100+50; repeatable.
    #[arg(long, value_name = "TARGET@TICK+D", value_parser = clap::builder::ValueParser::new(parse_from_str::<PauseSpec>))]
    pub pause: Vec<PauseSpec>,
    /// Respawn every dead robot this many ticks after its death, at its last pose [default: never].
    #[arg(long, value_name = "TICKS")]
    pub respawn_after: Option<u64>,
    /// Restart limit: at most K respawns of one robot within --restart-window ticks [default: 3].
    #[arg(long, value_name = "K")]
    pub max_restarts: Option<u32>,
    /// Window of the restart limit, ticks [default: 1000].
    #[arg(long, value_name = "TICKS")]
    pub restart_window: Option<u64>,
    /// Random kills: probability per live robot per tick, seeded [default: 0].
    #[arg(long, value_name = "RATE")]
    pub chaos_kill_rate: Option<f64>,
    /// Which seeded initial layout to use [default: 0].
    #[arg(long, value_name = "K")]
    pub placement: Option<u32>,
    /// Output folder; must not exist or be empty [default: a fresh folder under runs/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also write poses.csv (every robot's true pose at every tick).
    #[arg(long)]
    pub poses: bool,
    /// Record the run to FILE as it happens (replay it with `supervisor replay FILE`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Open the live terminal view on the run.
    #[arg(long)]
    pub watch: bool,
    /// Serve the run to a browser while it runs (records it to DIR/recording.swarm) [default address: 127.0.0.1:8080].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    pub serve: Option<std::net::SocketAddr>,
    /// Folder holding radio-medium and robot-agent [default: next to this executable; env SWARM_BIN_DIR].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

fn parse_from_str<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse::<T>()
}

impl RunArgs {
    /// Applies the flags given over `s`.
    pub fn apply(&self, s: &mut shared::scenario::Scenario) {
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f.clone() { s.$f = v; } )* };
        }
        set!(
            robots,
            steps,
            seed,
            algorithm,
            alpha,
            beta,
            radius,
            step_length,
            noise,
            avoid_radius,
            bridge_inner_radius,
            transport,
            affinity,
            deadline_ms
        );
        set!(follow_heading, follow_timing, follow_priority, lone_turn);
        if let Some(v) = self.collision_avoidance {
            s.collision_avoidance = v.on();
        }
        if let Some(v) = self.bridge_avoidance {
            s.bridge_avoidance = v.on();
        }
        if self.control.is_some() {
            s.control = self.control;
        }
        if let Some(k) = self.placement {
            s.placement.index = k;
        }
        if self.out.is_some() {
            s.out = self.out.clone();
        }
        s.poses |= self.poses;
        if let Some(v) = self.tick_period_ms {
            s.tick_period_ms = v;
        }
        if let Some(v) = self.timing {
            s.timing = v;
        }
        let a = &mut s.asynchronous;
        macro_rules! set_async {
            ($($flag:ident => $f:ident),*) => { $( if let Some(v) = self.$flag { a.$f = v; } )* };
        }
        set_async!(physics_hz => physics_hz, time_scale => time_scale, sense_hz => sense_hz, control_hz => control_hz, jitter => jitter, drift => drift_ppm, radio_delay => radio_delay, radio_loss => radio_loss, liveness_ms => liveness_ms);
        let f = &mut s.faults;
        f.kill.extend(self.kill.iter().cloned());
        f.pause.extend(self.pause.iter().cloned());
        if self.respawn_after.is_some() {
            f.respawn_after = self.respawn_after;
        }
        if let Some(v) = self.max_restarts {
            f.max_restarts = v;
        }
        if let Some(v) = self.restart_window {
            f.restart_window = v;
        }
        if let Some(v) = self.chaos_kill_rate {
            f.chaos_kill_rate = v;
        }
    }
}
