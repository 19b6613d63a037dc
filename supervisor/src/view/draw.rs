//! A [`Scene`] to pixels on any plotters backend, in the order and with the sizes the
//! browser view uses (`assets/view.js` follows the same list): white ground, trails,
//! links, markers, title line.

pub use crate::observe::scene::PAD;
use crate::observe::scene::{faded, Camera, Scene, GROUND, LINK};
use plotters::coord::Shift;
use plotters::prelude::*;

/// Height of the title line, pixels.
pub const TITLE_PX: u32 = 28;
/// A marker is drawn at least this long, pixels: its corners are scaled about the robot
/// by `max(1, MIN_MARKER_PX / (MARKER · scale))` (the page does the same).
pub const MIN_MARKER_PX: f64 = 14.0;

/// How much a marker's corners are scaled about the robot at `scale` pixels per unit.
pub fn marker_zoom(scale: f64) -> f64 {
    (MIN_MARKER_PX / (crate::observe::scene::MARKER * scale)).max(1.0)
}

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// The camera a picture of `w × h` pixels uses for `scene` (below the title line).
pub fn camera_for(scene: &Scene, w: u32, h: u32) -> Camera {
    let mut c = Camera::fit(
        scene.bounds,
        PAD,
        f64::from(w),
        f64::from(h.saturating_sub(TITLE_PX)),
    );
    c.oy += f64::from(TITLE_PX);
    c
}

/// Draws `scene` with `camera` and a `title` over the whole of `area`.
pub fn draw_scene<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    scene: &Scene,
    camera: &Camera,
    title: &str,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| x.to_string();
    let px = |x: f64, y: f64| {
        let (a, b) = camera.to_px(x, y);
        (a.round() as i32, b.round() as i32)
    };
    area.fill(&rgb(GROUND)).map_err(e)?;
    for (i, t) in scene.trails.iter().enumerate() {
        let colour = scene.robots.get(i).map_or(LINK, |r| r.colour);
        let pts: Vec<(i32, i32)> = t.iter().map(|p| px(p[0], p[1])).collect();
        area.draw(&PathElement::new(pts, rgb(faded(colour)).stroke_width(2)))
            .map_err(e)?;
    }
    for [a, b] in &scene.links {
        let (p, q) = (&scene.robots[*a as usize], &scene.robots[*b as usize]);
        area.draw(&PathElement::new(
            vec![px(p.x, p.y), px(q.x, q.y)],
            rgb(LINK).stroke_width(1),
        ))
        .map_err(e)?;
    }
    for m in &scene.robots {
        let k = marker_zoom(camera.scale);
        let corners: Vec<(i32, i32)> = m
            .corners
            .iter()
            .map(|c| px(m.x + k * (c[0] - m.x), m.y + k * (c[1] - m.y)))
            .collect();
        area.draw(&Polygon::new(corners.clone(), rgb(m.colour).filled()))
            .map_err(e)?;
        let mut outline = corners;
        outline.push(outline[0]);
        area.draw(&PathElement::new(
            outline,
            RGBColor(40, 40, 40).stroke_width(1),
        ))
        .map_err(e)?;
    }
    area.draw(&Text::new(
        title.to_string(),
        (8, 6),
        (crate::observe::font::FONT, 16).into_font().color(&BLACK),
    ))
    .map_err(e)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observe::scene::{MARKER, TRAIL};

    #[test]
    fn the_page_draws_with_the_constants_the_video_and_the_terminal_use() {
        let js = include_str!("assets/view.js");
        for (name, v) in [
            ("PAD", PAD.to_string()),
            ("TITLE_PX", TITLE_PX.to_string()),
            ("TRAIL", TRAIL.to_string()),
            ("MARKER", MARKER.to_string()),
            ("MIN_MARKER_PX", MIN_MARKER_PX.to_string()),
        ] {
            assert!(
                js.contains(&format!("{name} = {v}")),
                "view.js: {name} = {v}"
            );
        }
        let [r, g, b] = LINK;
        assert!(
            js.contains(&format!("'#{r:02x}{g:02x}{b:02x}'")),
            "view.js: links"
        );
        assert!(
            js.contains("Math.floor((v + 2 * 255) / 3)"),
            "view.js: faded"
        );
        assert_eq!(faded([0, 255, 30]), [170, 255, 180]);
    }
}
