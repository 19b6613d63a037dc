//! `supervisor render RECORDING --out FILE.gif|FILE.mp4`: a recording as a video, frame by
//! frame with the browser view's drawing ([`super::draw`]). GIF through plotters' GIF
//! backend; MP4 by piping raw frames to `ffmpeg` (a clear error when it is missing).

use super::draw::{camera_for, draw_scene};
use super::runs::scene_of;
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
    if args.out.exists() {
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
    let mut src = open_whole(&args.recording)?;
    let last = src
        .last_tick()
        .ok_or_else(|| UsageError(format!("{}: no tick recorded", args.recording.display())))?;
    let from = args.from.unwrap_or(0);
    let to = args.to.unwrap_or(last);
    if from > to || to > last {
        return Err(UsageError(format!(
            "--from {from} --to {to}: the recording has ticks 0..={last}"
        ))
        .into());
    }
    register_font()?;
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
    let result = match format {
        Format::Gif => {
            let delay = 1000 / args.fps;
            let root = BitMapBackend::gif(&args.out, (w, h), delay)
                .map_err(|e| anyhow::anyhow!("{}: {e}", args.out.display()))?
                .into_drawing_area();
            (|| -> Result<()> {
                for &t in &ticks {
                    if stop.load(Ordering::Relaxed) {
                        bail!("interrupted");
                    }
                    let scene = scene_of(&mut src, Some(t), args.trail.min(t))
                        .map_err(|r| anyhow::anyhow!(r.message))?;
                    let cam = camera_for(&scene, w, h);
                    draw_scene(&root, &scene, &cam, &title(t, scene.subswarms))
                        .map_err(anyhow::Error::msg)?;
                    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
                    bar.inc(1);
                }
                Ok(())
            })()
        }
        Format::Mp4 => mp4(args, &mut src, &ticks, stop, &bar, &title),
    };
    bar.finish_and_clear();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&args.out);
        return Err(e);
    }
    println!(
        "{} frames ({}x{}, {} fps) written to {}",
        ticks.len(),
        w,
        h,
        args.fps,
        args.out.display()
    );
    Ok(0)
}

fn mp4(
    args: &RenderArgs,
    src: &mut Source,
    ticks: &[u64],
    stop: &AtomicBool,
    bar: &indicatif::ProgressBar,
    title: &dyn Fn(u64, u32) -> String,
) -> Result<()> {
    let (w, h) = args.size;
    let mut child = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"])
        .args([
            "-s",
            &format!("{w}x{h}"),
            "-r",
            &args.fps.to_string(),
            "-i",
            "-",
        ])
        .args([
            "-pix_fmt",
            "yuv420p",
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
        ])
        .arg(&args.out)
        .stdin(Stdio::piped())
        .spawn()
        .context("starting ffmpeg")?;
    let mut pipe = child.stdin.take().context("ffmpeg stdin")?;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    let drawn = (|| -> Result<()> {
        for &t in ticks {
            if stop.load(Ordering::Relaxed) {
                bail!("interrupted");
            }
            let scene = scene_of(src, Some(t), args.trail.min(t))
                .map_err(|r| anyhow::anyhow!(r.message))?;
            {
                let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
                let cam = camera_for(&scene, w, h);
                draw_scene(&root, &scene, &cam, &title(t, scene.subswarms))
                    .map_err(anyhow::Error::msg)?;
                root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
            }
            pipe.write_all(&buf).context("writing to ffmpeg")?;
            bar.inc(1);
        }
        Ok(())
    })();
    drop(pipe);
    let status = child.wait().context("waiting for ffmpeg")?;
    drawn?;
    if !status.success() {
        bail!("ffmpeg failed ({status})");
    }
    Ok(())
}

/// A recording indexed to its end; exit 2 when it cannot be read.
fn open_whole(path: &Path) -> Result<Source> {
    if !path.is_file() {
        return Err(UsageError(format!("{}: no such recording", path.display())).into());
    }
    let mut src = Source::new(path);
    loop {
        let before = src.last_tick();
        src.poll(Duration::from_millis(500));
        if src.finished() || src.last_tick() == before {
            break;
        }
    }
    if src.scenario().is_none() {
        return Err(UsageError(format!("{}: {}", path.display(), src.status())).into());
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
