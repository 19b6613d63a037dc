//! The `supervisor run` command line: a flag for every row of the settings table
//! ([`shared::scenario::settings`]) and the few flags of the run itself, and how they are
//! laid over a [`Scenario`](shared::scenario::Scenario). Every setting can also be set in
//! the scenario TOML under its key; flags override the file.

use clap::{Arg, ArgAction, ArgMatches, Args, Command, FromArgMatches};
use shared::scenario::settings::{self, Setting, Syntax};
use shared::scenario::{OutOfType, Scenario};
use std::path::PathBuf;

/// Where `--serve` (and `supervisor serve`) listens unless told otherwise.
pub const SERVE_ADDR: &str = "127.0.0.1:8080";

/// `supervisor run` flags.
#[derive(Args, Debug, Default)]
pub struct RunArgs {
    /// Scenario file (TOML); flags override its fields.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// The settings given as flags.
    #[command(flatten)]
    pub settings: Given,
    /// Record the run to FILE as it happens (replay it with `supervisor replay FILE`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Open the live terminal view on the run.
    #[arg(long)]
    pub watch: bool,
    /// Serve the run to a browser while it runs.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = SERVE_ADDR,
        help = format!("Serve the run to a browser while it runs (records it to DIR/recording.swarm) [default address: {SERVE_ADDR}]"))]
    pub serve: Option<std::net::SocketAddr>,
    /// Folder holding radio-medium, robot-agent and robot-agent-python (for Python controllers) [default: next to this executable; env SWARM_BIN_DIR].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// The settings a command line gives, in the table's order, each with its texts (a
/// repeatable flag's in the order given).
#[derive(Clone, Debug, Default)]
pub struct Given(pub Vec<(&'static Setting, Vec<String>)>);

/// The flag of a setting that has one.
fn arg(s: &'static Setting) -> Option<Arg> {
    let flag = s.flag.as_deref()?.strip_prefix("--")?;
    let a = Arg::new(s.key).long(flag).help(s.help());
    Some(match s.syntax {
        Syntax::Present => a.action(ArgAction::SetTrue),
        syntax => {
            let a = a.value_name(s.value).action(match syntax {
                Syntax::Append | Syntax::Replace => ArgAction::Append,
                _ => ArgAction::Set,
            });
            let a = match s.names {
                Some(names) if names == ["on", "off"] => a.value_parser(names.to_vec()),
                _ => a.value_parser(clap::builder::ValueParser::new(move |t: &str| {
                    s.check(t).map(|()| t.to_string())
                })),
            };
            // A negative number or time reaches the validator, which names the range,
            // instead of clap's "unexpected argument '-4'".
            match syntax {
                Syntax::Millis => a.allow_hyphen_values(true),
                _ => a.allow_negative_numbers(s.number),
            }
        }
    })
}

impl Args for Given {
    fn augment_args(cmd: Command) -> Command {
        settings::table()
            .iter()
            .filter_map(arg)
            .fold(cmd, Command::arg)
    }
    fn augment_args_for_update(cmd: Command) -> Command {
        Self::augment_args(cmd)
    }
}

impl FromArgMatches for Given {
    fn from_arg_matches(m: &ArgMatches) -> Result<Self, clap::Error> {
        let mut given = Vec::new();
        for s in settings::table().iter().filter(|s| s.flag.is_some()) {
            if s.syntax == Syntax::Present {
                if m.get_flag(s.key) {
                    given.push((s, Vec::new()));
                }
            } else if let Some(v) = m.get_many::<String>(s.key) {
                given.push((s, v.cloned().collect()));
            }
        }
        Ok(Self(given))
    }
    fn update_from_arg_matches(&mut self, m: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(m)?;
        Ok(())
    }
}

impl Given {
    /// The async-only flags given (they mean nothing in lockstep, which refuses them).
    pub fn async_only_flags(&self) -> Vec<&'static str> {
        self.0
            .iter()
            .filter(|(s, _)| s.async_only)
            .filter_map(|(s, _)| s.flag.as_deref())
            .collect()
    }

    /// Lays the flags given over `s`. A whole-number flag its field's type cannot hold
    /// (a negative count, say) sets the field to the type's maximum and is returned, the
    /// first such one, so that the caller reports it with the validator's range.
    pub fn apply(&self, s: &mut Scenario) -> Result<Option<OutOfType>, String> {
        let mut bad = None;
        for (setting, texts) in &self.0 {
            let o = setting
                .apply(s, texts)
                .map_err(|e| format!("{}: {e}", setting.flag.as_deref().unwrap_or(setting.key)))?;
            bad = bad.or(o);
        }
        Ok(bad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Run {
        #[command(flatten)]
        args: RunArgs,
    }

    fn parse(argv: &[&str]) -> Result<RunArgs, clap::Error> {
        Run::try_parse_from(std::iter::once("run").chain(argv.iter().copied())).map(|r| r.args)
    }

    #[test]
    fn times_take_ms_or_s_and_whole_numbers_keep_their_sign() {
        let mut s = Scenario::default();
        let a = parse(&[
            "--robots",
            "-4",
            "--seed",
            "7",
            "--deadline-ms",
            "2s",
            "--radio-delay",
            "20ms+0.01s",
            "--liveness-ms",
            "1.5s",
        ])
        .unwrap();
        let bad = a.settings.apply(&mut s).unwrap().unwrap();
        assert_eq!((bad.field, bad.value), ("robots", -4));
        assert_eq!(s.robots, u32::MAX);
        assert_eq!((s.seed, s.deadline_ms), (7, 2000));
        assert_eq!(s.asynchronous.liveness_ms, 1500.0);
        assert_eq!(
            (
                s.asynchronous.radio_delay.fixed_ms,
                s.asynchronous.radio_delay.random_ms
            ),
            (20.0, 10.0)
        );
        let mut n = Scenario::default();
        let a = parse(&["--radio-delay", "normal:20ms,0.005s"]).unwrap();
        assert_eq!(a.settings.apply(&mut n), Ok(None));
        let d = n.asynchronous.radio_delay;
        assert_eq!((d.fixed_ms, d.random_ms), (20.0, 5.0));
        assert!(parse(&["--deadline-ms", "1.5ms"]).is_err());
        assert!(parse(&["--liveness-ms", "5min"])
            .unwrap_err()
            .to_string()
            .contains("ms or s"));
        assert!(parse(&["--robots", "many"])
            .unwrap_err()
            .to_string()
            .contains("not a whole number"));
    }

    #[test]
    fn flags_lay_over_the_file_as_their_syntax_says() {
        let mut s = Scenario::from_toml(
            "poses = false\n[faults]\nkill = [\"1@5\"]\n[[hosts]]\nname = \"a\"\nendpoint = \"tcp/a:1\"\n",
        )
        .unwrap();
        let a = parse(&[
            "--kill",
            "2@6",
            "--kill",
            "3@7",
            "--host",
            "b=tcp/b:1",
            "--host",
            "c=tcp/c:1:25%",
            "--poses",
            "--collision-avoidance",
            "off",
            "--drift",
            "5",
            "--placement",
            "2",
        ])
        .unwrap();
        assert_eq!(a.settings.apply(&mut s), Ok(None));
        assert_eq!(s.faults.kill.len(), 3, "kills add to the file's");
        let names: Vec<&str> = s.hosts.iter().map(|h| h.name.as_str()).collect();
        assert_eq!(names, ["b", "c"], "hosts replace the file's");
        assert_eq!(s.hosts[1].percent, Some(25.0));
        assert!(s.poses && !s.collision_avoidance);
        assert_eq!((s.asynchronous.drift_ppm, s.placement.index), (5.0, 2));
        assert_eq!(a.settings.async_only_flags(), ["--drift"]);
        assert!(parse(&["--collision-avoidance", "maybe"]).is_err());
    }

    #[test]
    fn help_shows_each_default_once() {
        let cmd = <Run as clap::CommandFactory>::command();
        for a in cmd.get_arguments() {
            let help = a.get_help().map(ToString::to_string).unwrap_or_default();
            let shown = help.matches("[default").count() + a.get_default_values().len().min(1);
            assert!(shown <= 1, "--{}: {help}", a.get_id());
        }
        let robots = cmd
            .get_arguments()
            .find(|a| a.get_id() == "robots")
            .unwrap();
        assert_eq!(
            robots.get_help().unwrap().to_string(),
            "Number of robots [default: 20]"
        );
    }
}
