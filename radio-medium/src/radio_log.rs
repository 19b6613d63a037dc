//! `--radio-log FILE`: one CSV row per broadcast offered on a link in a lockstep run —
//! each live robot's sensed neighbour that had a broadcast in flight at a tick — and
//! whether the link delivered it.
//!
//! Columns: `tick_sent,tick_delivered,sender,receiver,outcome,why,distance,loss`.
//! `tick_delivered` is empty for a lost message; `outcome` is `delivered` or `lost`;
//! `why` names the model's state (`bernoulli`, `ge-good`, `ge-bad`, `distance`, or
//! `none` with no loss model); `loss` is the probability the link lost it with. Pairs
//! out of sensing range are no rows: they never hear each other. A log holds at most
//! [`MAX_ROWS`] rows (about 0.3 GB); past it the rest is left out and the run warns once.
//!
//! The log is rebuilt from the world the robots sensed, by the same code that heard
//! ([`crate::Sensing::heard`]), so the medium and the in-process engine write the same.

use crate::delay::Dropped;
use crate::link::bad_at;
use crate::Fate;
use crate::{Medium, SenseScratch};
use shared::faults::RadioFaultKind;
use shared::scenario::RadioLoss;
use shared::wire::{Neighbour, MAX_NEIGHBOURS};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// The most rows a log holds.
pub const MAX_ROWS: u64 = 5_000_000;

/// The CSV header.
pub const HEADER: &str = "tick_sent,tick_delivered,sender,receiver,outcome,why,distance,loss";

/// A radio log being written.
pub struct RadioLog {
    out: BufWriter<File>,
    rows: u64,
    scratch: SenseScratch,
    neighbours: Box<[Neighbour; MAX_NEIGHBOURS]>,
}

impl RadioLog {
    /// Creates (or truncates) the log at `path` and writes its header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        Ok(Self {
            out,
            rows: 0,
            scratch: SenseScratch::default(),
            neighbours: Box::new([Neighbour::EMPTY; MAX_NEIGHBOURS]),
        })
    }

    /// Writes the rows of `tick`: what each live robot heard or lost at it, from the
    /// world as it is before the tick's step.
    pub fn tick(&mut self, medium: &Medium, tick: u64) -> std::io::Result<()> {
        if self.rows >= MAX_ROWS {
            return Ok(());
        }
        let p = medium.params();
        let robots = &medium.world().robots;
        for id in 0..p.robots {
            // A frozen robot's frame is not sensed: nothing is offered to it.
            if !medium.is_alive(id) || crate::freeze::frozen_at(&p.radio_faults, tick, id) {
                continue;
            }
            let (kept, _) =
                medium.sense_neighbours(tick, id, &mut self.neighbours, &mut self.scratch);
            for k in 0..kept {
                let n = self.neighbours[k];
                if medium.in_flight(n.id).is_none() {
                    continue;
                }
                let (a, b) = (&robots[id as usize], &robots[n.id as usize]);
                let d = (a.x - b.x).hypot(a.y - b.y);
                let fate = medium.fate(tick, id, n.id);
                if let Fate::Held(_) = fate {
                    // Its row is written when it arrives or is dropped.
                    continue;
                }
                let delivered = (fate == Fate::Heard).then_some(tick);
                self.row(medium, tick, n.id, id, d, delivered, None)?;
                if self.rows >= MAX_ROWS {
                    return Ok(());
                }
            }
            for h in medium.arrivals(id).0 {
                self.row(
                    medium,
                    h.offered,
                    h.sender,
                    id,
                    h.distance,
                    Some(tick),
                    None,
                )?;
            }
        }
        for (h, dropped) in medium.dropped_held() {
            let why = match dropped {
                Dropped::Dead => "dead",
                Dropped::Overflow => "overflow",
                Dropped::Frozen => "sensor-freeze",
            };
            self.row(
                medium,
                h.offered,
                h.sender,
                h.receiver,
                h.distance,
                None,
                Some(why),
            )?;
        }
        Ok(())
    }

    /// One row: the broadcast `from` sent, offered to `id` at `offered`, the two `d`
    /// apart then; heard at `delivered` or lost (`dropped` names why after a hold).
    #[allow(clippy::too_many_arguments)]
    fn row(
        &mut self,
        medium: &Medium,
        offered: u64,
        from: u32,
        id: u32,
        d: f64,
        delivered: Option<u64>,
        dropped: Option<&str>,
    ) -> std::io::Result<()> {
        if self.rows >= MAX_ROWS {
            return Ok(());
        }
        let p = medium.params();
        let robots = &medium.world().robots;
        let (a, b) = (&robots[id as usize], &robots[from as usize]);
        // A radio fault's cut is named first: it loses the broadcast whatever the link. Only
        // a lost broadcast is looked up, and only one lost when offered (now).
        let fault = (delivered.is_none() && dropped.is_none())
            .then(|| {
                p.radio_faults
                    .iter()
                    .find(|f| crate::cut(f, offered, id, from, a, b))
            })
            .flatten();
        let why = match (dropped, fault.map(|f| f.kind)) {
            (Some(why), _) => why,
            (None, Some(RadioFaultKind::Mute)) => "mute",
            (None, Some(RadioFaultKind::Deaf)) => "deaf",
            (None, Some(RadioFaultKind::Partition)) => "partition",
            (None, Some(RadioFaultKind::SensorBias)) => "sensor-bias",
            (None, Some(RadioFaultKind::SensorFreeze)) => "sensor-freeze",
            (None, None) => why(&p.loss, p.link_seed(id, from), offered),
        };
        let loss = p.link_loss(offered, id, from, d);
        let sent = offered.saturating_sub(1);
        let (delivered, outcome) = match delivered {
            Some(t) => (t.to_string(), "delivered"),
            None => (String::new(), "lost"),
        };
        writeln!(
            self.out,
            "{sent},{delivered},{from},{id},{outcome},{why},{d},{loss}"
        )?;
        self.rows += 1;
        if self.rows == MAX_ROWS {
            tracing::warn!("the radio log holds {MAX_ROWS} rows; the rest is left out");
        }
        Ok(())
    }

    /// Flushes what is buffered.
    pub fn finish(mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

/// The model's name, and a Gilbert–Elliott link's state at `tick`.
fn why(loss: &RadioLoss, link: u64, tick: u64) -> &'static str {
    if loss.is_none() {
        return "none";
    }
    match *loss {
        RadioLoss::Bernoulli { .. } => "bernoulli",
        RadioLoss::Distance { .. } => "distance",
        RadioLoss::GilbertElliott { p_gb, p_bg, .. } => {
            if bad_at(link, tick, p_gb, p_bg) {
                "ge-bad"
            } else {
                "ge-good"
            }
        }
    }
}
