//! `supervisor render RECORDING --out FILE.gif|FILE.mp4`: a recording as a video, frame by
//! frame with the browser view's drawing ([`super::draw`]). GIF through the `gif` encoder;
//! MP4 by piping raw frames to `ffmpeg` (a clear error when it is missing). Frames go to
//! a hidden file beside `--out`, renamed to it only when complete, so a failure (a full
//! disk, Ctrl-C, ffmpeg) leaves nothing. A damaged or unfinished recording is refused as
//! `replay` refuses it, unless `--partial`.

use super::draw::{camera_for, draw_scene};
use super::runs::scene_of;
use crate::observe::files::OpenError;
use crate::observe::font::register_font;
use crate::observe::record::Source;
use crate::usage::UsageError;
use anyhow::{bail, Context, Result};
use clap::Args;
use plotters::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// `supervisor render` flags.
#[derive(Args, Debug, Clone)]
pub struct RenderArgs {
    /// The recording (`supervisor run --record FILE`, or a run folder's recording.swarm).
    pub recording: PathBuf,
    /// Output file: .gif, or .mp4 (needs ffmpeg on the PATH); must not exist.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// First tick [default: 0].
    #[arg(long, value_name = "T")]
    pub from: Option<u64>,
    /// Last tick [default: the last recorded].
    #[arg(long, value_name = "T")]
    pub to: Option<u64>,
    /// Frames per second of the video, 1..=60.
    #[arg(long, value_name = "F", default_value_t = 20)]
    pub fps: u32,
    /// Frame size in pixels, WxH.
    #[arg(long, value_name = "WxH", default_value = "640x480", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Every K-th tick becomes a frame.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub every: u64,
    /// Ticks of trail behind each robot.
    #[arg(long, value_name = "T", default_value_t = crate::observe::scene::TRAIL)]
    pub trail: u64,
    /// Draw as much of a damaged or unfinished recording as is readable, instead of
    /// refusing it.
    #[arg(long)]
    pub partial: bool,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s:?}: expected WxH, e.g. 640x480"))?;
    let n = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|&v| (64..=4096).contains(&v))
            .ok_or_else(|| format!("{s:?}: width and height are 64..=4096 pixels"))
    };
    Ok((n(w)?, n(h)?))
}

enum Format {
    Gif,
    Mp4,
}

/// The ticks drawn: `from..=to` every `every`.
pub fn frame_ticks(from: u64, to: u64, every: u64) -> Vec<u64> {
    (from..=to).step_by(every.max(1) as usize).collect()
}

/// Where the video goes: a hidden file beside `--out` while frames are written, renamed
/// to `--out` (never over a file) when the last frame is in; removed on any failure.
struct Staged {
    tmp: PathBuf,
    out: PathBuf,
}

impl Staged {
    /// Creates the hidden file: a missing or unwritable folder is bad input.
    fn create(out: &Path) -> Result<Self, UsageError> {
        let bad = |why: String| {
            UsageError(format!(
                "--out {}: {why}; nothing was written",
                out.display()
            ))
        };
        let folder = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        if !folder.is_dir() {
            return Err(bad(format!(
                "the folder {} does not exist",
                folder.display()
            )));
        }
        let name = out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let ext = out.extension().and_then(|e| e.to_str()).unwrap_or_default();
        // The extension stays last: ffmpeg picks the container from it.
        let tmp = folder.join(format!(".{name}.{}.partial.{ext}", std::process::id()));
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| bad(format!("cannot write in {}: {e}", folder.display())))?;
        Ok(Self {
            tmp,
            out: out.to_path_buf(),
        })
    }

    /// Puts the finished file at `--out`.
    fn commit(self) -> Result<()> {
        let linked = std::fs::hard_link(&self.tmp, &self.out);
        let _ = std::fs::remove_file(&self.tmp);
        let out = self.out.clone();
        std::mem::forget(self);
        linked.map_err(|e| {
            anyhow::Error::from(UsageError(format!(
                "--out {}: {e}; nothing was written",
                out.display()
            )))
        })
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.tmp);
    }
}

/// `supervisor render`.
pub fn main(args: &RenderArgs, stop: &AtomicBool) -> Result<u8> {
    let format = match args.out.extension().and_then(|e| e.to_str()) {
        Some("gif") => Format::Gif,
        Some("mp4") => Format::Mp4,
        _ => {
            return Err(UsageError(format!(
                "--out {}: the file must end in .gif or .mp4",
                args.out.display()
            ))
            .into())
        }
    };
    if args.out.exists() || args.out.is_symlink() {
        return Err(UsageError(format!(
            "--out {}: file exists; nothing is overwritten",
            args.out.display()
        ))
        .into());
    }
    if !(1..=60).contains(&args.fps) {
        return Err(UsageError(format!("--fps {}: must be 1..=60", args.fps)).into());
    }
    if args.every == 0 {
        return Err(UsageError("--every 0: must be at least 1".into()).into());
    }
    if matches!(format, Format::Mp4) && find_program("ffmpeg").is_none() {
        return Err(UsageError(format!(
            "--out {}: MP4 needs the program `ffmpeg` on the PATH, which is missing \
             (install it, e.g. `apt-get install ffmpeg`, or write a .gif)",
            args.out.display()
        ))
        .into());
    }
    let mut src = open_whole(&args.recording, args.partial)?;
    let last = src
        .last_tick()
        .ok_or_else(|| UsageError(format!("{}: no tick recorded", args.recording.display())))?;
    let from = args.from.unwrap_or(0);
    let to = args.to.unwrap_or(last);
    for (flag, value) in [("--from", from), ("--to", to)] {
        if value > last {
            return Err(UsageError(format!(
                "{flag} {value}: {} has ticks 0..={last} only",
                args.recording.display()
            ))
            .into());
        }
    }
    if from > to {
        return Err(UsageError(format!("--from {from} is after --to {to}")).into());
    }
    register_font()?;
    let staged = Staged::create(&args.out)?;
    let s = src.scenario().cloned().unwrap_or_default();
    let ticks = frame_ticks(from, to, args.every);
    let (w, h) = args.size;
    let bar = indicatif::ProgressBar::new(ticks.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {eta}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let title = |t: u64, subswarms: u32| {
        format!(
            "{} · {} robots · α = {} · seed {} · tick {t} · {subswarms} sub-swarm{}",
            s.algorithm,
            s.robots,
            s.alpha,
            s.seed,
            if subswarms == 1 { "" } else { "s" }
        )
    };
    let frames = Frames {
        args,
        src: &mut src,
        ticks: &ticks,
        stop,
        bar: &bar,
        title: &title,
    };
    let result = match format {
        Format::Gif => write_gif(&staged.tmp, frames),
        Format::Mp4 => write_mp4(&staged.tmp, frames),
    };
    bar.finish_and_clear();
    // The hidden file goes with `staged` on failure: nothing is left at --out.
    result.with_context(|| format!("--out {}: nothing was written", args.out.display()))?;
    staged.commit()?;
    say!(
        "{} frames ({}x{}, {} fps) written to {}",
        ticks.len(),
        w,
        h,
        args.fps,
        args.out.display()
    );
    Ok(0)
}

/// The video's frames, drawn one after the other into one buffer.
struct Frames<'a> {
    args: &'a RenderArgs,
    src: &'a mut Source,
    ticks: &'a [u64],
    stop: &'a AtomicBool,
    bar: &'a indicatif::ProgressBar,
    title: &'a dyn Fn(u64, u32) -> String,
}

impl Frames<'_> {
    /// Draws each tick into an RGB buffer of the frame size and hands it to `put`;
    /// stops at a signal.
    fn each(self, mut put: impl FnMut(&[u8]) -> Result<()>) -> Result<()> {
        let (w, h) = self.args.size;
        let mut buf = vec![0u8; (w * h * 3) as usize];
        for &t in self.ticks {
            if self.stop.load(Ordering::Relaxed) {
                bail!("interrupted");
            }
            let scene = scene_of(self.src, Some(t), self.args.trail.min(t))
                .map_err(|r| anyhow::anyhow!(r.message))?;
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let cam = camera_for(&scene, w, h);
            draw_scene(&root, &scene, &cam, &(self.title)(t, scene.subswarms))
                .map_err(anyhow::Error::msg)?;
            root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
            drop(root);
            put(&buf)?;
            self.bar.inc(1);
        }
        Ok(())
    }
}

fn write_gif(path: &Path, frames: Frames) -> Result<()> {
    let (w, h) = frames.args.size;
    let file = std::fs::File::create(path).context("creating the file")?;
    // The encoder's error is the I/O error and has it as its source: say it once.
    let writing = |e: gif::EncodingError| anyhow::anyhow!("writing: {e}");
    let mut enc = gif::Encoder::new(std::io::BufWriter::new(file), w as u16, h as u16, &[])
        .map_err(writing)?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(writing)?;
    // GIF delays are in hundredths of a second.
    let delay = ((1000 / frames.args.fps + 5) / 10) as u16;
    frames.each(|buf| {
        let mut f = gif::Frame::from_rgb_speed(w as u16, h as u16, buf, 10);
        f.delay = delay;
        enc.write_frame(&f).map_err(writing)
    })?;
    let file = enc
        .into_inner()
        .map_err(|e| anyhow::anyhow!("writing: {e}"))?;
    let file = file
        .into_inner()
        .map_err(|e| e.into_error())
        .context("writing")?;
    file.sync_all().context("writing")?;
    Ok(())
}

fn write_mp4(path: &Path, frames: Frames) -> Result<()> {
    let (w, h) = frames.args.size;
    let fps = frames.args.fps;
    let mut child = Command::new("ffmpeg")
        .args([
            "-y",
            "-loglevel",
            "error",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args(["-s", &format!("{w}x{h}"), "-r", &fps.to_string(), "-i", "-"])
        .args([
            "-pix_fmt",
            "yuv420p",
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        ])
        .arg(path)
        .stdin(Stdio::piped())
        .spawn()
        .context("starting ffmpeg")?;
    let mut pipe = child.stdin.take().context("ffmpeg stdin")?;
    let drawn = frames.each(|buf| pipe.write_all(buf).context("writing to ffmpeg"));
    drop(pipe);
    let status = child.wait().context("waiting for ffmpeg")?;
    drawn?;
    if !status.success() {
        bail!("ffmpeg failed ({status})");
    }
    Ok(())
}

/// A recording indexed to its end; bad input (exit 2) when it cannot be read, and a
/// damaged or unfinished one unless `partial` (then a warning says what is left out).
fn open_whole(path: &Path, partial: bool) -> Result<Source> {
    let shown = path.display();
    let file = crate::observe::files::open_named(path).map_err(|e| {
        UsageError(match e {
            OpenError::Missing => format!("{shown}: no such recording"),
            OpenError::Kind(k) => format!("{shown}: {k}, not a recording file"),
            e => format!("{shown}: {e}"),
        })
    })?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    if size == 0 {
        return Err(
            UsageError(format!("{shown}: an empty file (0 bytes), not a recording")).into(),
        );
    }
    let mut src = Source::opened(path, file);
    loop {
        let before = src.last_tick();
        src.poll(Duration::from_millis(500));
        if src.finished() || src.last_tick() == before {
            break;
        }
    }
    if src.scenario().is_none() {
        let why = if src.unreadable() {
            src.status()
        } else {
            format!("the file ends inside its header ({size} bytes): not a whole recording")
        };
        return Err(UsageError(format!("{shown}: {why}")).into());
    }
    if src.end().is_none() {
        let upto = src
            .last_tick()
            .map_or("no tick".to_string(), |t| format!("ticks 0..={t}"));
        let why = match src.damage() {
            Some(d) => d.to_string(),
            None => {
                format!("no end record (the run was killed or is still going); readable: {upto}")
            }
        };
        if !partial {
            return Err(UsageError(format!(
                "{shown}: {why}; `supervisor render --partial` draws {upto}; nothing written"
            ))
            .into());
        }
        eprintln!("warning: {shown}: {why}; drawing {upto} only (--partial)");
    }
    Ok(src)
}

/// The program's path if it is on the PATH.
fn find_program(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join(name))
            .find(|f| f.is_file())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_frames() {
        assert_eq!(parse_size("640x480"), Ok((640, 480)));
        assert!(parse_size("10x10").is_err());
        assert!(parse_size("abc").is_err());
        assert_eq!(frame_ticks(0, 10, 5), vec![0, 5, 10]);
        assert_eq!(frame_ticks(3, 3, 1), vec![3]);
    }
}
