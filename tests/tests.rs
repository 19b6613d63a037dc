//! Integration tests: each starts the real `supervisor`, `radio-medium` and `robot-agent`
//! binaries and checks what they leave on disk and on the machine.

mod common;
mod lockstep;
mod teardown;
