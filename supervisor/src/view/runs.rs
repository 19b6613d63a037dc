//! The runs under the served folder: which exist, what they were, whether they are still
//! being written, and their recordings, opened once and followed while they grow.
//!
//! A run id is the name of a folder directly under the served folder, nothing else: no
//! separator, no `.` or `..`, and it must resolve inside that folder. Only a run's own
//! files are read (`summary.json`, `scenario.toml`, `metrics.csv`, `events.csv` and its
//! recording, which may be the link `supervisor run --record` leaves); nothing is written.

use crate::observe::record::Source;
use crate::observe::record::RUN_RECORDING;
use crate::observe::scene::Scene;
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

/// Why a request about runs fails: the status it answers with and a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Refusal {
    /// HTTP status.
    pub status: u16,
    /// What is wrong, for the user.
    pub message: String,
}

fn refuse(status: u16, message: impl Into<String>) -> Refusal {
    Refusal {
        status,
        message: message.into(),
    }
}

/// At most this many ticks per `ticks` request.
pub const MAX_TICKS_PER_REQUEST: u64 = 500;
/// Trails are at most this many ticks long.
pub const MAX_TRAIL: u64 = 200;

/// The served folder and the recordings opened so far.
pub struct Runs {
    root: PathBuf,
    sources: Mutex<HashMap<String, Source>>,
}

/// One line of the index.
#[derive(Debug, Serialize)]
pub struct RunInfo {
    /// The folder name.
    pub id: String,
    /// The resolved scenario's main fields (from `scenario.toml`), if readable.
    pub scenario: Value,
    /// `summary.json`'s `reason`, or `running` while there is no summary yet.
    pub reason: String,
    /// The last metrics row (`summary.json`'s `final`).
    pub r#final: Value,
    /// Whether a recording exists.
    pub recording: bool,
    /// Whether the run is still being written (no `summary.json` yet).
    pub live: bool,
}

impl Runs {
    /// The runs under `root` (which must be a folder).
    pub fn new(root: &Path) -> std::io::Result<Self> {
        Ok(Self {
            root: std::fs::canonicalize(root)?,
            sources: Mutex::new(HashMap::new()),
        })
    }

    /// The folder served.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The folder of run `id`, or why there is none.
    pub fn dir(&self, id: &str) -> Result<PathBuf, Refusal> {
        let plain = !id.is_empty()
            && id != "."
            && id != ".."
            && !id.contains(['/', '\\', '\0'])
            && id.len() <= 255;
        if !plain {
            return Err(refuse(400, format!("{id:?} is not a run id")));
        }
        let dir = self.root.join(id);
        match std::fs::canonicalize(&dir) {
            Ok(d) if d.parent() == Some(self.root.as_path()) && d.is_dir() => Ok(d),
            Ok(_) => Err(refuse(400, format!("{id:?} is not a run folder"))),
            Err(_) => Err(refuse(404, format!("no run {id:?}"))),
        }
    }

    /// Every run folder, newest name first.
    pub fn list(&self) -> Vec<RunInfo> {
        let mut ids: Vec<String> = std::fs::read_dir(&self.root)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|id| self.dir(id).is_ok())
            .collect();
        ids.sort_unstable_by(|a, b| b.cmp(a));
        ids.into_iter().map(|id| self.info(&id)).collect()
    }

    fn info(&self, id: &str) -> RunInfo {
        let dir = self.root.join(id);
        let summary: Option<Value> = std::fs::read_to_string(dir.join("summary.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok());
        let scenario: Option<toml::Value> = std::fs::read_to_string(dir.join("scenario.toml"))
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
            reason: summary
                .as_ref()
                .and_then(|s| s["reason"].as_str().map(str::to_string))
                .unwrap_or_else(|| "running".into()),
            r#final: summary.as_ref().map_or(Value::Null, |s| s["final"].clone()),
            recording: dir.join(RUN_RECORDING).exists(),
            live: summary.is_none(),
        }
    }

    /// Runs `f` on run `id`'s recording, indexed as far as it is written now.
    pub fn with_source<T>(
        &self,
        id: &str,
        f: impl FnOnce(&mut Source) -> Result<T, Refusal>,
    ) -> Result<T, Refusal> {
        let dir = self.dir(id)?;
        let path = dir.join(RUN_RECORDING);
        if !path.exists() {
            return Err(refuse(404, format!("run {id:?} has no recording")));
        }
        let mut sources = self
            .sources
            .lock()
            .map_err(|_| refuse(500, "recording cache poisoned"))?;
        let src = sources
            .entry(id.to_string())
            .or_insert_with(|| Source::new(&path));
        src.poll(Duration::from_millis(500));
        if src.scenario().is_none() {
            return Err(refuse(422, format!("run {id:?}: {}", src.status())));
        }
        f(src)
    }

    /// What the page needs first: the scenario, the recorded ticks, the events, the state.
    pub fn meta(&self, id: &str) -> Result<Value, Refusal> {
        // The id is checked before any of its files is read.
        self.dir(id)?;
        let info = self.info(id);
        self.with_source(id, |src| {
            Ok(json!({
                "id": id,
                "scenario": src.scenario(),
                "last_tick": src.last_tick(),
                "finished": src.finished(),
                "status": src.status(),
                "events": src.events(),
                "reason": info.reason,
                "live": !src.finished(),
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
        self.with_source(id, |src| {
            let last = in_range(src, to)?;
            let mut out = Vec::new();
            for t in from..=to.min(last) {
                let rec = src.load(t).map_err(|e| refuse(500, e))?;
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
        if trail > MAX_TRAIL {
            return Err(refuse(400, format!("trail is at most {MAX_TRAIL} ticks")));
        }
        self.with_source(id, |src| scene_of(src, t, trail))
    }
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
    Scene::recorded(src, t, trail).map_err(|e| refuse(500, e))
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

/// A run's CSV file as JSON: `{"columns": [...], "rows": [[...], ...]}`, numbers where
/// the cell parses as one.
pub fn csv_json(path: &Path) -> Result<Value, Refusal> {
    let mut r =
        csv::Reader::from_path(path).map_err(|_| refuse(404, format!("no {}", file_name(path))))?;
    let columns: Vec<String> = r
        .headers()
        .map_err(|e| refuse(500, e.to_string()))?
        .iter()
        .map(str::to_string)
        .collect();
    let mut rows = Vec::new();
    for rec in r.records() {
        // A row being written is torn: stop before it.
        let Ok(rec) = rec else { break };
        if rec.len() != columns.len() {
            break;
        }
        rows.push(Value::Array(
            rec.iter()
                .map(|c| {
                    c.parse::<f64>()
                        .ok()
                        .and_then(serde_json::Number::from_f64)
                        .map_or_else(|| Value::String(c.to_string()), Value::Number)
                })
                .collect(),
        ));
    }
    Ok(json!({"columns": columns, "rows": rows}))
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned())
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
        let runs = Runs::new(&root).unwrap();
        assert!(runs.dir("a-run").is_ok());
        for (id, status) in [
            ("..", 400),
            (".", 400),
            ("../etc", 400),
            ("a-run/../..", 400),
            ("", 400),
            ("a-file", 400),
            ("nope", 404),
        ] {
            assert_eq!(runs.dir(id).map_err(|r| r.status), Err(status), "{id:?}");
        }
        assert_eq!(runs.list().len(), 1);
        let _ = std::fs::remove_dir_all(&root);
    }
}
