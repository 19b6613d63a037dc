//! The settings that are one of a few names, each declared by `named_option!`: its
//! variants, their names in files and on the command line, `FromStr` (whose error lists
//! the names) and `Display`.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Defines a scenario option: a kebab-case enum with its names, `FromStr` (the error
/// lists the names), `Display`, and what a flag and the settings table need of it.
macro_rules! named_option {
    (
        $(#[$doc:meta])*
        $name:ident $(default $default:ident)? {
            $($(#[$vdoc:meta])* $variant:ident = $text:literal),+ $(,)?
        }
    ) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "kebab-case")]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }

        impl $name {
            /// Every name, in declaration order.
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            /// The name used on the command line and in files.
            pub fn name(self) -> &'static str {
                match self { $(Self::$variant => $text),+ }
            }
        }

        impl FromStr for $name {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, String> {
                match s {
                    $($text => Ok(Self::$variant),)+
                    _ => Err(format!("one of {}", Self::NAMES.join(", "))),
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl crate::settings::Shown for $name {
            fn show(&self) -> String {
                self.name().into()
            }
            fn names() -> Option<&'static [&'static str]> {
                Some(Self::NAMES)
            }
        }

        impl crate::settings::Value for $name {
            fn parse(text: &str) -> crate::settings::Parsed<Self> {
                super::values::parsed(text)
            }
        }

        $(impl Default for $name {
            fn default() -> Self {
                Self::$default
            }
        })?
    };
}
pub(super) use named_option;

named_option! {
    /// Which heading a robot asked to Follow turns to (improved, §5.3: robots in the
    /// zone "should change its angle to the same as the bridged robot in the center").
    FollowHeading {
        /// The leader's own compass heading, carried in its broadcast. Default.
        Exact = "exact",
        /// The follower's compass plus the centre of the leader's BOM orientation sector:
        /// the leader's heading to within ±11.25° (the reading before the broadcast
        /// carried the heading).
        Bom = "bom",
    }
}

named_option! {
    /// When a robot knows it is in a bridge robot's annulus (improved, §5.3).
    FollowTiming {
        /// From its own ranges of this tick: it senses the bridge robot at a range in the
        /// annulus (ranges are symmetric), and that robot's broadcast shows it has
        /// another connection. Default.
        Sensed = "sensed",
        /// From the Follow flag in the bridge robot's broadcast, which that robot set
        /// from its frame of the tick before: one tick late.
        Signal = "signal",
    }
}

named_option! {
    /// How "the robot with higher ID gets priority" (improved, §5.3) is applied.
    FollowPriority {
        /// Along chains: each broadcast names the root of the Follow chain its sender is
        /// in and the hops to it; a robot follows the asker with the highest root, and in
        /// a mutual Follow the side whose root is higher wins. Default.
        Chain = "chain",
        /// Within a pair: in a mutual Follow the higher id wins; asked by several, a
        /// robot follows the highest id.
        Pair = "pair",
    }
}

named_option! {
    /// What the density turn of a disconnected robot does when it senses no one now or
    /// at the tick before (improved, transition 2 with an empty neighbourhood).
    LoneTurn {
        /// A 180° U-turn, the thesis's blind turn (§5.3). With α = 1 a lost robot then
        /// turns back every second tick and stays where it is.
        Uturn = "uturn",
        /// No turn: with no neighbour to turn towards the robot keeps the heading it
        /// took towards the last density it saw. Default.
        Keep = "keep",
    }
}

named_option! {
    /// How the processes of a run talk.
    Transport {
        /// One OS process per robot and one medium, over iceoryx2 shared memory.
        Iceoryx2 = "iceoryx2",
        /// The same controller and medium code in one process.
        Inproc = "inproc",
        /// The thesis's macroscopic matrix model (grid alpha only).
        Matrix = "matrix",
    }
}

named_option! {
    /// Timing mode.
    Timing {
        /// Tick by tick, every live robot answers each frame before the world steps.
        Lockstep = "lockstep",
        /// Free-running robots and a real-time medium (see [`super::AsyncTiming`]).
        Async = "async",
    }
}

named_option! {
    /// Where the medium and robot processes may run (transport iceoryx2).
    ///
    /// On this kind of machine (a 2-vCPU VM) waking a process on the other, idle vCPU costs
    /// tens of µs, so a small lockstep fleet runs 2.5-3.7x faster on one CPU than spread
    /// over two; from about 100 robots both CPUs pay, and a bigger fleet is fastest when
    /// the robots a process wakes together share its CPU (measured: BENCHMARKS.md).
    Affinity default Auto {
        /// `single` for lockstep runs of at most [`Affinity::SINGLE_UP_TO`] robots, `split`
        /// from [`Affinity::SPLIT_FROM`], `spread` between. Async runs spread: their timing is
        /// what they study. Default.
        Auto = "auto",
        /// The medium and every robot on one CPU (the one the supervisor is on at start).
        Single = "single",
        /// The robots dealt over the CPUs in blocks that are woken together — each port
        /// worker's robots, with their worker, or else each doorbell group — so that a wake-up
        /// stays on its CPU; the medium wherever the scheduler puts it.
        Split = "split",
        /// Wherever the scheduler puts them.
        Spread = "spread",
    }
}

named_option! {
    /// How robot processes are started (transport iceoryx2). Either way every robot is a
    /// process of its own that opens its own ports and enters the same box before its
    /// controller runs (docs/robots.md); a fork skips the dynamic loader an `exec` pays
    /// per robot (BENCHMARKS.md, "Start-up by a fork server").
    Spawn default Fork {
        /// Robots with a Rust controller are forked from one loaded `robot-agent` of the
        /// run (its fork server). Exec stays where a fork cannot serve: Python robots (an
        /// interpreter is not forked) and a `--bin-dir` robot binary that is not built on
        /// `robot_agent::cli` (it cannot be a fork server). Default.
        Fork = "fork",
        /// One `exec` of the robot binary per robot.
        Exec = "exec",
    }
}

/// What [`Affinity`] comes to for a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CpuLayout {
    /// Every process of the run on one CPU.
    One,
    /// Robots (and port workers) on the CPU of their block; see [`Affinity::Split`].
    Split,
    /// No pinning.
    Any,
}

impl Affinity {
    /// Largest lockstep fleet `auto` keeps on one CPU.
    pub const SINGLE_UP_TO: u32 = 64;
    /// Smallest lockstep fleet `auto` splits (measured here: split was 3-13 % slower
    /// than spread at 100 robots, 4-29 % faster at 200, and faster at every size up to
    /// 10,000).
    pub const SPLIT_FROM: u32 = 128;

    /// The layout of a run of `robots` with `timing`.
    pub fn layout(self, robots: u32, timing: Timing) -> CpuLayout {
        match self {
            Self::Auto if timing != Timing::Lockstep => CpuLayout::Any,
            Self::Auto if robots <= Self::SINGLE_UP_TO => CpuLayout::One,
            Self::Auto if robots < Self::SPLIT_FROM => CpuLayout::Any,
            Self::Auto | Self::Split => CpuLayout::Split,
            Self::Single => CpuLayout::One,
            Self::Spread => CpuLayout::Any,
        }
    }
}
