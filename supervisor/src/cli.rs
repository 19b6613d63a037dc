//! The top of the command line (clap): it only composes the subcommands, whose arguments
//! live next to the code that runs them.

use crate::fleet::relay::RelayArgs;
use crate::hosts::{agent::HostArgs, bridge::StandInArgs, keys::KeysArgs};
use crate::lab::{plot::PlotArgs, study::StudyArgs, sweep::SweepArgs, verify::VerifyArgs};
use crate::observe::{replay::ReplayArgs, watch::WatchArgs};
use crate::scenario::RunArgs;
use crate::view::{render::RenderArgs, server::ServeArgs};
use clap::{Parser, Subcommand};

/// Run robot swarms as real processes over shared memory.
#[derive(Parser, Debug)]
#[command(version, about, propagate_version = true)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
// One value per process: the size difference between variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run one scenario and write its results.
    Run(RunArgs),
    /// Run a grid of scenarios (the thesis's chapter-6 protocol by default).
    Sweep(SweepArgs),
    /// Redraw the plots of a sweep folder without rerunning it.
    Plot(PlotArgs),
    /// Rebuild a run's outputs from its recording.
    Replay(ReplayArgs),
    /// Watch a running run or a recording in the terminal.
    Watch(WatchArgs),
    /// Sweep one setting over values and plot what it does to the swarm and its recovery.
    Study(StudyArgs),
    /// Serve the runs of a folder to a browser: index, replay and live view, JSON API.
    Serve(ServeArgs),
    /// Draw a recording as an animated GIF or an MP4 video.
    Render(RenderArgs),
    /// Rerun a recording's scenario and report the first tick whose world differs.
    Verify(VerifyArgs),
    /// Internal: the process of a run that maps its shared memory (started by `run`).
    #[command(name = "fleet-relay", hide = true)]
    FleetRelay(RelayArgs),
    /// Serve runs on this machine: robots of a supervisor elsewhere (see docs/hosts.md,
    /// "Several machines").
    Host(HostArgs),
    /// Make the credentials of the hosts' link: a CA, a certificate and key per machine.
    Keys(KeysArgs),
    /// Internal: the process that stands in for one remote host's robots (started by `run`).
    #[command(name = "bridge", hide = true)]
    Bridge,
    /// Internal: holds one remote robot's node for the medium (started by a bridge).
    #[command(name = "stand-in", hide = true)]
    StandIn(StandInArgs),
}
