//! `supervisor verify REC`: reruns the scenario a recording holds and compares the
//! rerun's world with the recorded one, tick by tick, by the world hash every tick of a
//! recording carries (`record::world_hash`; for recordings older than the hash, the hash
//! of the recorded truth). It reports the first tick whose hash differs, with the first
//! robot whose truth differs there, or `identical, N ticks`.
//!
//! Only lockstep runs are deterministic (bit for bit, across transports); an async run
//! is verified all the same, and will differ (its robots run on their own clocks): the
//! report says so. The rerun runs in a scratch folder that is removed afterwards.

use crate::observe::output::Reason;
use crate::observe::record::{world_hash, Item, Reader, TickRecord};
use crate::usage::UsageError;
use anyhow::{Context, Result};
use clap::Args;
use shared::scenario::Timing;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// `supervisor verify` flags.
#[derive(Args, Debug)]
pub struct VerifyArgs {
    /// The recording (written by `supervisor run --record FILE`).
    #[arg(value_name = "REC")]
    pub file: PathBuf,
    /// The folder holding `radio-medium` and `robot-agent` [default: $SWARM_BIN_DIR, or
    /// the supervisor's own folder].
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// Where two runs first differ.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Every tick's hash is equal.
    Identical {
        /// Ticks compared.
        ticks: u64,
    },
    /// Tick `tick` differs; `robot` is the first robot whose truth differs, if one does.
    Differs {
        /// The first tick whose hash differs.
        tick: u64,
        /// The first robot whose truth differs at it.
        robot: Option<u32>,
    },
    /// One run has fewer ticks than the other: the first `common` are identical.
    Shorter {
        /// Ticks of the recording.
        recorded: u64,
        /// Ticks of the rerun.
        rerun: u64,
    },
}

/// The hash a tick carries, or that of its truth.
fn hash_of(t: &TickRecord) -> u64 {
    t.world_hash.unwrap_or_else(|| world_hash(&t.truth))
}

/// Compares two runs' ticks in order.
pub fn compare(
    recorded: impl IntoIterator<Item = TickRecord>,
    rerun: impl IntoIterator<Item = TickRecord>,
) -> Verdict {
    let (mut a, mut b) = (recorded.into_iter(), rerun.into_iter());
    let mut ticks = 0u64;
    loop {
        match (a.next(), b.next()) {
            (Some(x), Some(y)) => {
                if hash_of(&x) != world_hash(&y.truth) {
                    let robot = x
                        .truth
                        .iter()
                        .zip(&y.truth)
                        .position(|(p, q)| p != q)
                        .map(|i| i as u32);
                    return Verdict::Differs {
                        tick: x.header.tick,
                        robot,
                    };
                }
                ticks += 1;
            }
            (None, None) => return Verdict::Identical { ticks },
            (x, y) => {
                let rest = |first: Option<TickRecord>, it: &mut dyn Iterator<Item = TickRecord>| {
                    first.map_or(0, |_| 1 + it.count() as u64)
                };
                return Verdict::Shorter {
                    recorded: ticks + rest(x, &mut a),
                    rerun: ticks + rest(y, &mut b),
                };
            }
        }
    }
}

/// A recording's ticks (as far as it is readable) and whether it was whole.
fn ticks_of(path: &Path) -> Result<(Vec<TickRecord>, Option<String>)> {
    let mut r = Reader::open(path)
        .with_context(|| format!("opening {}", path.display()))?
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let mut ticks = Vec::new();
    loop {
        match r.next_item() {
            Ok(Some(Item::Tick(t))) => ticks.push(t),
            Ok(Some(_)) => {}
            Ok(None) => return Ok((ticks, None)),
            Err(e) => return Ok((ticks, Some(e.to_string()))),
        }
    }
}

/// Runs `supervisor verify`; exit code 0 identical, 1 different.
pub fn main(args: &VerifyArgs, stop: &AtomicBool) -> Result<u8> {
    let reader = match Reader::open(&args.file) {
        Ok(Ok(r)) => r,
        Ok(Err(e)) => return Err(UsageError(format!("REC {}: {e}", args.file.display())).into()),
        Err(e) => return Err(UsageError(format!("REC {}: {e}", args.file.display())).into()),
    };
    let mut s = reader.scenario().clone();
    drop(reader);
    let scratch = std::env::temp_dir().join(format!("swarm-verify-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&scratch);
    std::fs::create_dir_all(&scratch)?;
    let (dir, rec) = (scratch.join("run"), scratch.join("rerun.swarm"));
    s.out = Some(dir.clone());
    s.trace = None;
    // The rerun must not overwrite the recorded run's radio log.
    s.radio_log = None;
    let result = (|| -> Result<(Verdict, Option<String>)> {
        std::fs::create_dir_all(&dir)?;
        let outcome = crate::run::execute_with(
            &s,
            &dir,
            args.bin_dir.as_deref(),
            stop,
            Some(&rec),
            false,
            None,
        )?;
        if outcome.summary.reason != Reason::Completed {
            anyhow::bail!("the rerun ended {}", outcome.summary.reason);
        }
        let (recorded, damage) = ticks_of(&args.file)?;
        let (rerun, _) = ticks_of(&rec)?;
        Ok((compare(recorded, rerun), damage))
    })();
    let _ = std::fs::remove_dir_all(&scratch);
    let (verdict, damage) = result?;
    if let Some(d) = damage {
        say!("the recording is readable only in part ({d}): its readable ticks are compared");
    }
    let code = match verdict {
        Verdict::Identical { ticks } => {
            say!("identical, {ticks} ticks");
            0
        }
        Verdict::Differs { tick, robot } => {
            let who = robot.map_or(String::new(), |r| format!(" (robot {r} first)"));
            say!("differs at tick {tick}{who}");
            1
        }
        Verdict::Shorter { recorded, rerun } => {
            say!("the recording has {recorded} ticks, the rerun {rerun}; the common ones are identical");
            1
        }
    };
    if code != 0 && s.timing == Timing::Async {
        say!("(an async run is not deterministic: its robots run on their own clocks)");
    }
    Ok(code)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::wire::{RobotTruth, SnapshotHeader};

    fn run(ticks: u64, n: u32) -> Vec<TickRecord> {
        (0..ticks)
            .map(|t| {
                let truth: Vec<RobotTruth> = (0..n)
                    .map(|i| RobotTruth {
                        x: f64::from(i) + 0.1 * t as f64,
                        y: f64::from(i),
                        heading: 0.5,
                        state: 0,
                        alive: 1,
                        _pad: [0; 6],
                    })
                    .collect();
                TickRecord {
                    header: SnapshotHeader {
                        tick: t,
                        ..Default::default()
                    },
                    wall_ns: 0,
                    world_hash: Some(world_hash(&truth)),
                    truth,
                }
            })
            .collect()
    }

    #[test]
    fn the_same_run_is_identical_and_a_planted_difference_is_found_at_its_tick_and_robot() {
        assert_eq!(
            compare(run(20, 5), run(20, 5)),
            Verdict::Identical { ticks: 20 }
        );
        let mut planted = run(20, 5);
        planted[7].truth[3].heading = f64::from_bits(0.5f64.to_bits() + 1);
        assert_eq!(
            compare(run(20, 5), planted),
            Verdict::Differs {
                tick: 7,
                robot: Some(3)
            }
        );
        // A recorded hash that is not its truth's (a recording changed after the fact).
        let mut recorded = run(20, 5);
        recorded[11].world_hash = Some(1);
        assert_eq!(
            compare(recorded, run(20, 5)),
            Verdict::Differs {
                tick: 11,
                robot: None
            }
        );
        assert_eq!(
            compare(run(20, 5), run(15, 5)),
            Verdict::Shorter {
                recorded: 20,
                rerun: 15
            }
        );
    }
}
