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
    #[arg(long, value_name = "N", allow_negative_numbers = true, value_parser = parse_whole)]
    pub robots: Option<Whole>,
    /// Steps to run; ticks 0..=T are recorded [default: 500].
    #[arg(long, value_name = "T", allow_negative_numbers = true, value_parser = parse_whole)]
    pub steps: Option<Whole>,
    /// Run seed [default: 1].
    #[arg(long, value_name = "S", allow_negative_numbers = true, value_parser = parse_whole)]
    pub seed: Option<Whole>,
    /// Controller: alpha (grid alpha; alias alpha-grid), alpha-continuous, beta, improved [default: improved].
    #[arg(long, value_name = "NAME", value_parser = clap::builder::ValueParser::new(parse_from_str::<Algorithm>))]
    pub algorithm: Option<Algorithm>,
    /// α, the neighbours a robot must keep [default: 1; 1..robots-1].
    #[arg(long, value_name = "A", allow_negative_numbers = true, value_parser = parse_whole)]
    pub alpha: Option<Whole>,
    /// β, shared connections the beta algorithm keeps [default: 1].
    #[arg(long, value_name = "B", allow_negative_numbers = true, value_parser = parse_whole)]
    pub beta: Option<Whole>,
    /// Connectivity radius r [default: 1.0].
    #[arg(long, value_name = "R", allow_negative_numbers = true)]
    pub radius: Option<f64>,
    /// Step length d per tick [default: 0.1].
    #[arg(long, value_name = "D", allow_negative_numbers = true)]
    pub step_length: Option<f64>,
    /// Range noise: none, thesis:P (±P % with random sign), gaussian:SIGMA [default: none].
    #[arg(long, value_name = "MODEL", value_parser = clap::builder::ValueParser::new(parse_from_str::<Noise>))]
    pub noise: Option<Noise>,
    /// Avoidance radius r_a [default: 0.2; less than r].
    #[arg(long, value_name = "RA", allow_negative_numbers = true)]
    pub avoid_radius: Option<f64>,
    /// Inner radius of the bridge-avoidance annulus [default: 0.8; less than r].
    #[arg(long, value_name = "RB", allow_negative_numbers = true)]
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
    /// CPUs of the medium and robots: auto (lockstep: one CPU up to 64 robots, split from 128), single, split, spread [default: auto].
    #[arg(long, value_name = "MODE", value_parser = clap::builder::ValueParser::new(parse_from_str::<Affinity>))]
    pub affinity: Option<Affinity>,
    /// Robots per port worker process on the medium's side, a multiple of 64; 0: auto (workers of 1,024 above 1,024 robots) [default: 0].
    #[arg(long, value_name = "N", allow_hyphen_values = true, value_parser = parse_whole)]
    pub robots_per_port_worker: Option<Whole>,
    /// Lockstep deadline for a robot's action, ms (or 2s) [default: 2000].
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = parse_whole_ms)]
    pub deadline_ms: Option<Whole>,
    /// Timing mode: lockstep (deterministic) or async (free-running robots, real-time medium) [default: lockstep].
    #[arg(long, value_name = "MODE", value_parser = clap::builder::ValueParser::new(parse_from_str::<Timing>))]
    pub timing: Option<Timing>,
    /// Async: physics steps per run-clock second [default: 50].
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub physics_hz: Option<f64>,
    /// Async: run clock / wall clock, > 1 runs faster than real time [default: 1].
    #[arg(long, value_name = "X", allow_negative_numbers = true)]
    pub time_scale: Option<f64>,
    /// Async: frames per robot per run-clock second [default: 50].
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub sense_hz: Option<f64>,
    /// Async: each robot's control-loop rate [default: 50].
    #[arg(long, value_name = "HZ", allow_negative_numbers = true)]
    pub control_hz: Option<f64>,
    /// Async: control-period jitter as a fraction of the period, 0..1 [default: 0].
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true)]
    pub jitter: Option<f64>,
    /// Async: largest per-robot clock drift, ppm (each robot draws its own, seeded) [default: 0].
    #[arg(long, value_name = "PPM", allow_negative_numbers = true)]
    pub drift: Option<f64>,
    /// Async: delay of broadcasts and frames, FIXED[+RANDOM] ms (or with units: 20ms+5ms, 0.02s) [default: 0].
    #[arg(long, value_name = "MS[+MS]", allow_hyphen_values = true, value_parser = parse_delay)]
    pub radio_delay: Option<Delay>,
    /// Async: probability a broadcast or frame is lost, 0..1 [default: 0].
    #[arg(long, value_name = "P", allow_negative_numbers = true)]
    pub radio_loss: Option<f64>,
    /// Async: a robot silent this long (run-clock ms, or 2s) is declared dead [default: 2000].
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = parse_ms)]
    pub liveness_ms: Option<f64>,
    /// Lockstep: shortest wall time of a tick, ms (or 0.5s; 0 = as fast as possible) [default: 0].
    #[arg(long, value_name = "MS", allow_hyphen_values = true, value_parser = parse_whole_ms)]
    pub tick_period_ms: Option<Whole>,
    /// Kill robots: ID[,ID...]@TICK, #N@TICK (N random live robots) or P%@TICK; repeatable.
    #[arg(long, value_name = "TARGET@TICK", value_parser = clap::builder::ValueParser::new(parse_from_str::<KillSpec>))]
    pub kill: Vec<KillSpec>,
    /// Pause robots (SIGSTOP, then SIGCONT): TARGET@TICK+DURATION, e.g. 7@100+50; repeatable.
    #[arg(long, value_name = "TARGET@TICK+D", value_parser = clap::builder::ValueParser::new(parse_from_str::<PauseSpec>))]
    pub pause: Vec<PauseSpec>,
    /// Respawn every dead robot this many ticks after its death, at its last pose [default: never].
    #[arg(long, value_name = "TICKS", allow_negative_numbers = true, value_parser = parse_whole)]
    pub respawn_after: Option<Whole>,
    /// Restart limit: at most K respawns of one robot within --restart-window ticks [default: 3].
    #[arg(long, value_name = "K", allow_negative_numbers = true, value_parser = parse_whole)]
    pub max_restarts: Option<Whole>,
    /// Window of the restart limit, ticks [default: 1000].
    #[arg(long, value_name = "TICKS", allow_negative_numbers = true, value_parser = parse_whole)]
    pub restart_window: Option<Whole>,
    /// Random kills: probability per live robot per tick, seeded [default: 0].
    #[arg(long, value_name = "RATE", allow_negative_numbers = true)]
    pub chaos_kill_rate: Option<f64>,
    /// Which seeded initial layout to use [default: 0].
    #[arg(long, value_name = "K", allow_negative_numbers = true, value_parser = parse_whole)]
    pub placement: Option<Whole>,
    /// Output folder; must not exist or be empty [default: a fresh folder under runs/].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Also write poses.csv (every robot's true pose at every tick).
    #[arg(long)]
    pub poses: bool,
    /// Let robot controllers start processes inside their box (fork, exec); refused by
    /// default (see docs/robots.md).
    #[arg(long)]
    pub robot_processes: bool,
    /// Record the run to FILE as it happens (replay it with `supervisor replay FILE`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Open the live terminal view on the run.
    #[arg(long)]
    pub watch: bool,
    /// Serve the run to a browser while it runs (records it to DIR/recording.swarm) [default address: 127.0.0.1:8080].
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    pub serve: Option<std::net::SocketAddr>,
    /// Run robots on another machine running `supervisor host`: NAME=tls/ADDRESS:PORT[:SHARE], SHARE a count or a percentage (e.g. b=tls/10.0.0.2:7447:20, or :50%) [default share: an equal one]; repeatable, the rest stay local.
    #[arg(long, value_name = "NAME=ENDPOINT[:SHARE]", value_parser = clap::builder::ValueParser::new(parse_host))]
    pub host: Vec<shared::scenario::RemoteHost>,
    /// The keys folder of the hosts' link (`supervisor keys init`: ca.pem, supervisor.pem and .key, seal.key); required with hosts.
    #[arg(long, value_name = "DIR")]
    pub keys: Option<PathBuf>,
    /// An extra secret sealing orders to the hosts (a file of 16+ bytes, mode 0600, the same on every machine).
    #[arg(long, value_name = "FILE")]
    pub secret_file: Option<PathBuf>,
    /// Folder holding radio-medium, robot-agent and robot-agent-python (for Python controllers) [default: next to this executable; env SWARM_BIN_DIR].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// `NAME=tls/ADDRESS:PORT[:SHARE]`: a third colon-separated part is the share.
fn parse_host(s: &str) -> Result<shared::scenario::RemoteHost, String> {
    let (name, endpoint) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: NAME=tls/ADDRESS:PORT[:SHARE]"))?;
    let mut endpoint = endpoint.to_string();
    let (mut robots, mut percent) = (None, None);
    if endpoint.matches(':').count() >= 2 {
        let (e, share) = endpoint.rsplit_once(':').unwrap_or_default();
        let share = share.to_string();
        endpoint = e.to_string();
        match share.strip_suffix('%') {
            Some(p) => {
                percent = Some(
                    p.parse::<f64>()
                        .map_err(|_| format!("share {share:?}: a count or a percentage"))?,
                )
            }
            None => {
                robots = Some(
                    share
                        .parse::<u32>()
                        .map_err(|_| format!("share {share:?}: a count or a percentage"))?,
                )
            }
        }
    }
    Ok(shared::scenario::RemoteHost {
        name: name.to_string(),
        endpoint,
        robots,
        percent,
    })
}

fn parse_from_str<T: std::str::FromStr<Err = String>>(s: &str) -> Result<T, String> {
    s.parse::<T>()
}

/// A whole-number flag as typed, sign and all. The parser takes any whole number, so that
/// a negative one (or one past its field's type) reaches validation, which names the
/// field and what it allows, instead of clap's "unexpected argument '-4'".
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Whole(pub i128);

fn parse_whole(s: &str) -> Result<Whole, String> {
    s.trim()
        .parse::<i128>()
        .map(Whole)
        .map_err(|_| format!("{s:?} is not a whole number"))
}

/// A time in milliseconds: a number (milliseconds), or a number with `ms` or `s`.
pub fn parse_ms(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (num, scale) = if let Some(n) = t.strip_suffix("ms") {
        (n, 1.0)
    } else if let Some(n) = t.strip_suffix('s') {
        (n, 1000.0)
    } else {
        (t, 1.0)
    };
    num.trim().parse::<f64>().map(|v| v * scale).map_err(|_| {
        format!("{s:?} is not a time: milliseconds (20), or a number with ms or s (20ms, 1.5s)")
    })
}

fn parse_whole_ms(s: &str) -> Result<Whole, String> {
    let ms = parse_ms(s)?;
    if !(ms.is_finite() && ms.fract() == 0.0 && ms.abs() < 1e30) {
        return Err(format!("{s:?} is not a whole number of milliseconds"));
    }
    Ok(Whole(ms as i128))
}

/// `FIXED[+RANDOM]` milliseconds, each part a time as [`parse_ms`] reads it.
fn parse_delay(s: &str) -> Result<Delay, String> {
    let (f, r) = s.split_once('+').unwrap_or((s, "0"));
    Ok(Delay {
        fixed_ms: parse_ms(f)?,
        random_ms: parse_ms(r)?,
    })
}

/// A whole-number flag's value that its field's type cannot hold: the field (as
/// `Scenario::validate` names it), the value, and what the type allows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OutOfType {
    /// The scenario field.
    pub field: &'static str,
    /// The value given.
    pub value: i128,
    /// The type's range, `0..=MAX`.
    pub range: String,
}

impl RunArgs {
    /// The async-only flags given (they mean nothing in lockstep, which refuses them).
    pub fn async_only_flags(&self) -> Vec<&'static str> {
        [
            ("--physics-hz", self.physics_hz.is_some()),
            ("--time-scale", self.time_scale.is_some()),
            ("--sense-hz", self.sense_hz.is_some()),
            ("--control-hz", self.control_hz.is_some()),
            ("--jitter", self.jitter.is_some()),
            ("--drift", self.drift.is_some()),
            ("--radio-delay", self.radio_delay.is_some()),
            ("--radio-loss", self.radio_loss.is_some()),
            ("--liveness-ms", self.liveness_ms.is_some()),
        ]
        .into_iter()
        .filter_map(|(f, given)| given.then_some(f))
        .collect()
    }

    /// Applies the flags given over `s`. A whole-number flag its field's type cannot hold
    /// (a negative count, say) sets the field to the type's maximum and is returned, the
    /// first such one, so that the caller reports it with the validator's range.
    pub fn apply(&self, s: &mut shared::scenario::Scenario) -> Option<OutOfType> {
        let mut bad = None;
        fn whole<T: TryFrom<i128> + Copy + std::fmt::Display>(
            v: Option<Whole>,
            field: &'static str,
            max: T,
            bad: &mut Option<OutOfType>,
        ) -> Option<T> {
            let v = v?;
            Some(T::try_from(v.0).unwrap_or_else(|_| {
                bad.get_or_insert(OutOfType {
                    field,
                    value: v.0,
                    range: format!("0..={max}"),
                });
                max
            }))
        }
        macro_rules! set_whole {
            ($($f:ident => $field:literal as $t:ty),*) => { $(
                if let Some(v) = whole(self.$f, $field, <$t>::MAX, &mut bad) { s.$f = v; }
            )* };
        }
        set_whole!(robots => "robots" as u32, steps => "steps" as u64, seed => "seed" as u64,
            alpha => "alpha" as u32, beta => "beta" as u32, deadline_ms => "deadline_ms" as u64,
            tick_period_ms => "tick_period_ms" as u64,
            robots_per_port_worker => "robots_per_port_worker" as u32);
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f.clone() { s.$f = v; } )* };
        }
        set!(
            algorithm,
            radius,
            step_length,
            noise,
            avoid_radius,
            bridge_inner_radius,
            transport,
            affinity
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
        if let Some(k) = whole(self.placement, "placement.index", u32::MAX, &mut bad) {
            s.placement.index = k;
        }
        if self.out.is_some() {
            s.out = self.out.clone();
        }
        s.poses |= self.poses;
        s.robot_processes |= self.robot_processes;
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
        if let Some(v) = whole(
            self.respawn_after,
            "faults.respawn_after",
            u64::MAX,
            &mut bad,
        ) {
            f.respawn_after = Some(v);
        }
        if let Some(v) = whole(self.max_restarts, "faults.max_restarts", u32::MAX, &mut bad) {
            f.max_restarts = v;
        }
        if let Some(v) = whole(
            self.restart_window,
            "faults.restart_window",
            u64::MAX,
            &mut bad,
        ) {
            f.restart_window = v;
        }
        if let Some(v) = self.chaos_kill_rate {
            f.chaos_kill_rate = v;
        }
        if !self.host.is_empty() {
            s.hosts = self.host.clone();
        }
        if self.keys.is_some() {
            s.keys = self.keys.clone();
        }
        if self.secret_file.is_some() {
            s.secret_file = self.secret_file.clone();
        }
        bad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_host_flag_takes_an_optional_count_or_percentage_after_the_port() {
        let h = parse_host("b=tcp/10.0.0.2:7447:20").unwrap();
        assert_eq!(
            (h.name.as_str(), h.endpoint.as_str()),
            ("b", "tcp/10.0.0.2:7447")
        );
        assert_eq!((h.robots, h.percent), (Some(20), None));
        let h = parse_host("c=tcp/host-c:7447:25%").unwrap();
        assert_eq!((h.robots, h.percent), (None, Some(25.0)));
        let h = parse_host("d=tcp/host-d:7447").unwrap();
        assert_eq!(
            (h.endpoint.as_str(), h.robots, h.percent),
            ("tcp/host-d:7447", None, None)
        );
        assert!(parse_host("tcp/host:7447").unwrap_err().contains("NAME="));
        assert!(parse_host("b=tcp/h:7447:many")
            .unwrap_err()
            .contains("share"));
    }

    #[test]
    fn times_take_ms_or_s_and_whole_numbers_keep_their_sign() {
        assert_eq!(parse_ms("20"), Ok(20.0));
        assert_eq!(parse_ms("20ms"), Ok(20.0));
        assert_eq!(parse_ms(" 1.5s "), Ok(1500.0));
        assert_eq!(parse_ms("-1s"), Ok(-1000.0));
        assert!(parse_ms("5min").unwrap_err().contains("ms or s"));
        assert_eq!(parse_whole_ms("2s"), Ok(Whole(2000)));
        assert!(parse_whole_ms("1.5ms").is_err());
        assert_eq!(
            parse_delay("20ms+0.01s"),
            Ok(Delay {
                fixed_ms: 20.0,
                random_ms: 10.0
            })
        );
        assert_eq!(parse_whole("-4"), Ok(Whole(-4)));
        let mut s = shared::scenario::Scenario::default();
        let args = RunArgs {
            robots: Some(Whole(-4)),
            seed: Some(Whole(7)),
            ..Default::default()
        };
        let bad = args.apply(&mut s).unwrap();
        assert_eq!((bad.field, bad.value), ("robots", -4));
        assert_eq!(s.seed, 7);
    }
}
