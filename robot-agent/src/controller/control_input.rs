//! The control input of thesis §4.2 (Table 4): from a tick on, the desired heading
//! replaces the robot's heading, `Direction(n+1) = (Input ⊕ Direction(n)) ⊕ Direction(n)`.

use shared::scenario::ControlInput;

/// The desired heading in radians if the input is active at `tick`.
pub fn active_heading(control: Option<ControlInput>, tick: u64) -> Option<f64> {
    control
        .filter(|c| tick >= c.from_tick)
        .map(|c| shared::geometry::wrap_angle(c.heading_deg.to_radians()))
}
