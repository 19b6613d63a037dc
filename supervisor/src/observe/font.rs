//! The font every picture uses (figures, video frames): DejaVu Sans, embedded, so a
//! picture looks the same on every machine and needs no installed fonts.

use anyhow::{anyhow, Result};
use plotters::style::FontStyle;

/// The family name every picture draws text with (see [`register_font`]).
pub const FONT: &str = "sans-serif";

static DEJAVU: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Makes [`FONT`] the built-in font (once per process).
pub fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE
        .get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, DEJAVU).is_ok());
    if ok {
        Ok(())
    } else {
        Err(anyhow!("the built-in font could not be loaded"))
    }
}
