//! The runs under the served folder: which exist, what they were, whether they are still
//! being written, and their recordings, opened once and followed while they grow.
//!
//! The served folder is opened once; a run id is the name of a real folder directly in
//! it (no link, no separator, not `.` or `..`). Only a run's own regular files are read,
//! through [`Folder`] (no link followed, nothing but a regular file opened, never a
//! blocking open): `summary.json`, `scenario.toml` (each at most [`SMALL_FILE`] bytes),
//! `metrics.csv` and `events.csv` (a page at a time, [`super::table`]) and the recording,
//! which may be the link `supervisor run --record` leaves ([`Folder::recording`]).
//! Nothing is written.
//!
//! A run is `live` exactly while its writer holds the run folder's lock
//! ([`crate::observe::files::RunFolderLock`]); its `reason` is `summary.json`'s, else
//! `running` while live, else `incomplete` (with the `problem`), the same in the index,
//! the run's JSON and the live stream.

use super::refusal::{refuse, Refusal};
use crate::observe::files::{read_capped, Folder, OpenError};
use crate::observe::output::Reason;
use crate::observe::record::Source;
use crate::observe::run_dir::RunDir;
use crate::observe::scene::Scene;
use crate::observe::spans::spans;
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::os::unix::fs::MetadataExt;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// At most this many ticks per `ticks` request.
pub const MAX_TICKS_PER_REQUEST: u64 = 500;
/// Trails are at most this many ticks long.
pub const MAX_TRAIL: u64 = 200;
/// `summary.json` and `scenario.toml` are read only up to this size, bytes.
pub const SMALL_FILE: u64 = 1 << 20;
/// The index lists at most this many runs (the newest names).
pub const MAX_LISTED: usize = 1000;
/// Recordings kept open at most (the least recently used is closed first).
pub const MAX_OPEN_RECORDINGS: usize = 16;
/// A run's JSON carries at most this many events.
pub const MAX_EVENTS: usize = 10_000;
/// A recording is indexed to at most this many ticks (16 bytes each: 32 MB).
pub const MAX_INDEXED_TICKS: usize = 2_000_000;
/// A recording's events are indexed to at most this many.
pub const MAX_INDEXED_EVENTS: usize = 100_000;

/// A recording opened for one run, and which file it is.
struct Opened {
    source: Arc<Mutex<Source>>,
    file_id: (u64, u64),
    used: u64,
}

/// The served folder and the recordings opened so far.
pub struct Runs {
    root: Folder,
    only: Option<String>,
    sources: Mutex<(HashMap<String, Opened>, u64)>,
}

/// What the index says of a run: how it ended, or that it has not (yet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Standing {
    /// It ended, for this reason (`summary.json`'s).
    Ended(Reason),
    /// No readable summary, and its writer still holds the folder.
    Running,
    /// No readable summary, and nothing holds the folder.
    Incomplete,
}

impl Standing {
    /// The word the API and the page show: the reason's, `running` or `incomplete`.
    pub fn word(self) -> &'static str {
        match self {
            Self::Ended(r) => r.word(),
            Self::Running => "running",
            Self::Incomplete => "incomplete",
        }
    }
}

impl Serialize for Standing {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.word())
    }
}

/// How a run stands, from what is on disk.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct RunState {
    /// See [`Standing`].
    pub reason: Standing,
    /// Whether its writer holds the run folder's lock now.
    pub live: bool,
    /// What is wrong with the run's files, if anything.
    pub problem: Option<String>,
}

/// One line of the index.
#[derive(Debug, Serialize)]
pub struct RunInfo {
    /// The folder name.
    pub id: String,
    /// The resolved scenario's main fields (from `scenario.toml`), if readable.
    pub scenario: Value,
    /// See [`RunState::reason`].
    pub reason: Standing,
    /// The last metrics row (`summary.json`'s `final`).
    pub r#final: Value,
    /// Whether a recording file is there (a regular file, or the `--record` link to one,
    /// that starts as a recording does).
    pub recording: bool,
    /// See [`RunState::live`].
    pub live: bool,
    /// See [`RunState::problem`].
    pub problem: Option<String>,
}

/// The refusal for a file of run `id` that cannot be read.
fn file_refusal(id: &str, name: &str, e: &OpenError) -> Refusal {
    match e {
        OpenError::Missing => refuse(404, format!("run {id:?} has no {name}")),
        OpenError::Link | OpenError::Kind(_) | OpenError::BadName => refuse(
            403,
            format!("run {id:?}: {name} {e}; the server reads only regular files inside --runs"),
        ),
        OpenError::TooLarge(_) => refuse(422, format!("run {id:?}: {name} {e}")),
        OpenError::Io(err) if err.kind() == std::io::ErrorKind::PermissionDenied => {
            refuse(403, format!("run {id:?}: {name}: {err}"))
        }
        OpenError::Io(err) => refuse(500, format!("run {id:?}: {name}: {err}")),
    }
}

impl Runs {
    /// The runs under `root` (a folder).
    pub fn new(root: &Path) -> Result<Self, OpenError> {
        Ok(Self {
            root: Folder::open(root)?,
            only: None,
            sources: Mutex::new((HashMap::new(), 0)),
        })
    }

    /// Exactly the one run folder `dir` (`run --serve`): no other run of its parent.
    pub fn single(dir: &Path) -> Result<Self, OpenError> {
        let id = dir
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or(OpenError::BadName)?
            .to_string();
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let mut runs = Self::new(parent)?;
        runs.root.folder(&id)?;
        runs.only = Some(id);
        Ok(runs)
    }

    /// The folder served.
    pub fn root(&self) -> &Path {
        self.root.path()
    }

    /// The folder of run `id`, or why there is none.
    pub fn dir(&self, id: &str) -> Result<Folder, Refusal> {
        if !crate::observe::files::plain_name(id) {
            return Err(refuse(400, format!("{id:?} is not a run id")));
        }
        if self.only.as_deref().is_some_and(|o| o != id) {
            return Err(refuse(
                404,
                format!("no run {id:?} (this server shows one run)"),
            ));
        }
        self.root.folder(id).map_err(|e| match e {
            OpenError::Missing => refuse(404, format!("no run {id:?}")),
            e => refuse(400, format!("{id:?} {e}: not a run folder")),
        })
    }

    /// Every run folder, newest name first, at most [`MAX_LISTED`].
    pub fn list(&self) -> Vec<RunInfo> {
        let mut ids = match &self.only {
            Some(id) => vec![id.clone()],
            None => self.root.folders().unwrap_or_default(),
        };
        ids.sort_unstable_by(|a, b| b.cmp(a));
        ids.truncate(MAX_LISTED);
        ids.iter()
            .filter_map(|id| Some(self.info(id, &self.dir(id).ok()?)))
            .collect()
    }

    /// `name` of a run as a small text file.
    fn small(run: &Folder, id: &str, name: &str) -> Result<String, Refusal> {
        let f = run.file(name).map_err(|e| file_refusal(id, name, &e))?;
        let bytes = read_capped(f, SMALL_FILE).map_err(|e| file_refusal(id, name, &e))?;
        String::from_utf8(bytes).map_err(|_| refuse(422, format!("run {id:?}: {name} is not text")))
    }

    /// How run `id` stands, and its summary if readable.
    pub fn state(&self, run: &Folder, id: &str) -> (RunState, Option<Value>) {
        let live = run.held();
        let summary = Self::small(run, id, RunDir::SUMMARY).and_then(|t| {
            let v: Value = serde_json::from_str(&t)
                .map_err(|e| refuse(422, format!("summary.json is not valid JSON ({e})")))?;
            match v
                .get("reason")
                .and_then(Value::as_str)
                .map(str::parse::<Reason>)
            {
                Some(Ok(reason)) => Ok((reason, v)),
                Some(Err(e)) => Err(refuse(422, format!("summary.json: {e}"))),
                None => Err(refuse(422, "summary.json has no \"reason\"")),
            }
        });
        match summary {
            Ok((reason, v)) => (
                RunState {
                    reason: Standing::Ended(reason),
                    live,
                    problem: None,
                },
                Some(v),
            ),
            Err(r) => {
                let problem = match (live, r.status) {
                    (true, 404) => None,
                    (false, 404) => Some(
                        "no summary.json, and no process holds the run folder (killed, or \
                         written by a version without the run folder lock)"
                            .to_string(),
                    ),
                    _ => Some(r.message),
                };
                let state = RunState {
                    reason: if live {
                        Standing::Running
                    } else {
                        Standing::Incomplete
                    },
                    live,
                    problem,
                };
                (state, None)
            }
        }
    }

    fn info(&self, id: &str, run: &Folder) -> RunInfo {
        let (state, summary) = self.state(run, id);
        let scenario: Option<toml::Value> = Self::small(run, id, RunDir::SCENARIO)
            .ok()
            .and_then(|t| toml::from_str(&t).ok());
        let field = |k: &str| {
            scenario
                .as_ref()
                .and_then(|s| s.get(k))
                .and_then(|v| serde_json::to_value(v).ok())
                .unwrap_or(Value::Null)
        };
        RunInfo {
            id: id.to_string(),
            scenario: json!({
                "algorithm": field("algorithm"),
                "robots": field("robots"),
                "steps": field("steps"),
                "alpha": field("alpha"),
                "seed": field("seed"),
                "transport": field("transport"),
                "timing": field("timing"),
                "radius": field("radius"),
            }),
            reason: state.reason,
            r#final: summary.map_or(Value::Null, |s| s["final"].clone()),
            recording: run
                .recording(RunDir::RECORDING)
                .is_ok_and(|f| starts_with_magic(&f)),
            live: state.live,
            problem: state.problem,
        }
    }

    /// The source of run `id`'s recording: the one opened before if it is the same file.
    fn source(&self, id: &str, run: &Folder) -> Result<Arc<Mutex<Source>>, Refusal> {
        let file = run
            .recording(RunDir::RECORDING)
            .map_err(|e| file_refusal(id, RunDir::RECORDING, &e))?;
        let meta = file.metadata().map_err(|e| refuse(500, e.to_string()))?;
        let file_id = (meta.dev(), meta.ino());
        let mut guard = self
            .sources
            .lock()
            .map_err(|_| refuse(500, "recording cache poisoned"))?;
        let (cache, clock) = &mut *guard;
        *clock += 1;
        if let Some(o) = cache.get_mut(id).filter(|o| o.file_id == file_id) {
            o.used = *clock;
            return Ok(o.source.clone());
        }
        if cache.len() >= MAX_OPEN_RECORDINGS && !cache.contains_key(id) {
            if let Some(oldest) = cache
                .iter()
                .min_by_key(|(_, o)| o.used)
                .map(|(k, _)| k.clone())
            {
                cache.remove(&oldest);
            }
        }
        let label = run.path().join(RunDir::RECORDING);
        let source = Arc::new(Mutex::new(
            Source::opened(&label, file).limited(MAX_INDEXED_TICKS, MAX_INDEXED_EVENTS),
        ));
        cache.insert(
            id.to_string(),
            Opened {
                source: source.clone(),
                file_id,
                used: *clock,
            },
        );
        Ok(source)
    }

    /// Runs `f` on run `id`'s recording, indexed as far as it is written now, and says
    /// whether the run is live. Only this run's recording is locked meanwhile.
    pub fn with_source<T>(
        &self,
        id: &str,
        f: impl FnOnce(&mut Source, bool) -> Result<T, Refusal>,
    ) -> Result<T, Refusal> {
        let run = self.dir(id)?;
        let source = self.source(id, &run)?;
        let live = run.held();
        let mut src = source
            .lock()
            .map_err(|_| refuse(500, "recording poisoned"))?;
        src.poll(Duration::from_millis(500));
        if src.scenario().is_none() {
            return Err(refuse(422, format!("run {id:?}: {}", src.status())));
        }
        f(&mut src, live)
    }

    /// What the page needs first: the scenario, the recorded ticks, the events, the state.
    pub fn meta(&self, id: &str) -> Result<Value, Refusal> {
        let run = self.dir(id)?;
        let (state, _) = self.state(&run, id);
        self.with_source(id, |src, _| {
            let events = src.events();
            Ok(json!({
                "id": id,
                "scenario": src.scenario(),
                "last_tick": src.last_tick(),
                "finished": src.finished(),
                "status": src.status(),
                "events": &events[..events.len().min(MAX_EVENTS)],
                "events_left_out": events.len().saturating_sub(MAX_EVENTS),
                "faults": spans(events).into_iter().take(MAX_EVENTS).collect::<Vec<_>>(),
                "reason": state.reason,
                "live": state.live,
                "problem": state.problem,
            }))
        })
    }

    /// The robots' truth of ticks `from..=to`.
    pub fn ticks(&self, id: &str, from: u64, to: u64) -> Result<Value, Refusal> {
        if to < from {
            return Err(refuse(400, format!("to ({to}) is before from ({from})")));
        }
        if to - from >= MAX_TICKS_PER_REQUEST {
            return Err(refuse(
                400,
                format!("at most {MAX_TICKS_PER_REQUEST} ticks per request (asked {from}..={to})"),
            ));
        }
        self.with_source(id, |src, _| {
            let last = in_range(src, to)?;
            let mut out = Vec::new();
            for t in from..=to.min(last) {
                let rec = src.load(t).map_err(|e| refuse(500, e.to_string()))?;
                let robots: Vec<Value> = rec
                    .truth
                    .iter()
                    .map(|r| {
                        json!({"x": r.x, "y": r.y, "heading": r.heading,
                               "state": r.state, "alive": r.alive == 1})
                    })
                    .collect();
                out.push(json!({"tick": t, "robots": robots}));
            }
            Ok(Value::Array(out))
        })
    }

    /// The display list of tick `t` (the newest with `None`), with `trail` ticks of
    /// trails.
    pub fn scene(&self, id: &str, t: Option<u64>, trail: u64) -> Result<Scene, Refusal> {
        check_trail(trail)?;
        self.with_source(id, |src, _| scene_of(src, t, trail))
    }

    /// A page of run `id`'s CSV file `name` (see [`super::table::page`]).
    pub fn table(
        &self,
        id: &str,
        name: &str,
        cursor: Option<u64>,
        limit: usize,
    ) -> Result<Value, Refusal> {
        let run = self.dir(id)?;
        let f = run.file(name).map_err(|e| file_refusal(id, name, &e))?;
        super::table::page(&f, name, cursor, limit)
    }
}

/// Whether `f` begins as a recording does.
fn starts_with_magic(f: &std::fs::File) -> bool {
    let mut head = [0u8; 8];
    std::os::unix::fs::FileExt::read_exact_at(f, &mut head, 0).is_ok()
        && head == crate::observe::record::format::MAGIC
}

/// A trail longer than [`MAX_TRAIL`] is refused (the scene and the live stream alike).
pub fn check_trail(trail: u64) -> Result<(), Refusal> {
    if trail > MAX_TRAIL {
        return Err(refuse(400, format!("trail is at most {MAX_TRAIL} ticks")));
    }
    Ok(())
}

/// The scene of tick `t` of `src` (the newest with `None`).
pub fn scene_of(src: &mut Source, t: Option<u64>, trail: u64) -> Result<Scene, Refusal> {
    let t = match t {
        Some(t) => {
            in_range(src, t)?;
            t
        }
        None => src
            .last_tick()
            .ok_or_else(|| refuse(404, "no tick recorded yet"))?,
    };
    Scene::recorded(src, t, trail).map_err(|e| refuse(500, e.to_string()))
}

fn in_range(src: &Source, t: u64) -> Result<u64, Refusal> {
    match src.last_tick() {
        Some(last) if t <= last => Ok(last),
        Some(last) => Err(refuse(
            416,
            format!("tick {t} is not recorded (ticks 0..={last})"),
        )),
        None => Err(refuse(
            416,
            format!("tick {t} is not recorded (no ticks yet)"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_are_plain_folder_names_inside_the_root() {
        let root = std::env::temp_dir().join(format!("runs-ids-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("a-run")).unwrap();
        std::fs::write(root.join("a-file"), b"x").unwrap();
        std::os::unix::fs::symlink(root.join("a-run"), root.join("a-link")).unwrap();
        let runs = Runs::new(&root).unwrap();
        assert!(runs.dir("a-run").is_ok());
        for (id, status) in [
            ("..", 400),
            (".", 400),
            ("../etc", 400),
            ("a-run/../..", 400),
            ("", 400),
            ("a-file", 400),
            ("a-link", 400),
            ("nope", 404),
        ] {
            assert_eq!(
                runs.dir(id).map_err(|r| r.status).err(),
                Some(status),
                "{id:?}"
            );
        }
        assert_eq!(runs.list().len(), 1);
        let one = Runs::single(&root.join("a-run")).unwrap();
        assert_eq!(one.list().len(), 1);
        assert_eq!(one.dir("a-link").map_err(|r| r.status).err(), Some(404));
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_run_is_live_only_while_its_folder_is_held_and_its_reason_is_from_disk() {
        let root = std::env::temp_dir().join(format!("runs-state-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        for d in ["empty", "corrupt", "unknown", "done", "going"] {
            std::fs::create_dir_all(root.join(d)).unwrap();
        }
        std::fs::write(root.join("corrupt/summary.json"), b"{\"reason\": \"compl").unwrap();
        std::fs::write(
            root.join("unknown/summary.json"),
            b"{\"reason\": \"exploded\"}",
        )
        .unwrap();
        std::fs::write(
            root.join("done/summary.json"),
            b"{\"reason\": \"completed\"}",
        )
        .unwrap();
        let _lock = crate::observe::files::RunFolderLock::take(&root.join("going")).unwrap();
        let runs = Runs::new(&root).unwrap();
        let state = |id: &str| runs.state(&runs.dir(id).unwrap(), id).0;
        assert_eq!(
            (state("empty").reason.word(), state("empty").live),
            ("incomplete", false),
            "the word the page shows"
        );
        assert!(state("empty").problem.is_some());
        let c = state("corrupt");
        assert_eq!((c.reason, c.live), (Standing::Incomplete, false));
        assert!(c.problem.unwrap().contains("not valid JSON"));
        let u = state("unknown");
        assert_eq!((u.reason, u.live), (Standing::Incomplete, false));
        assert!(u
            .problem
            .unwrap()
            .contains("\"exploded\" is not a run's reason"));
        assert_eq!(state("done").reason, Standing::Ended(Reason::Completed));
        let g = state("going");
        assert_eq!(
            (g.reason, g.live, g.problem),
            (Standing::Running, true, None)
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
