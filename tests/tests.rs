//! Integration tests: each starts the real `supervisor`, `radio-medium` and `robot-agent`
//! binaries and checks what they leave on disk and on the machine; `circles` reads the
//! sources instead, for import circles between modules.

mod algorithms;
mod circles;
mod coherence;
mod common;
mod docs;
mod faults;
mod hostile;
mod hosts;
mod hosts_security;
mod isolation;
mod lockstep;
mod netns;
mod python;
mod radio;
mod radio_delay;
mod readers;
mod record;
mod robots;
mod robust;
mod sweep;
mod teardown;
mod timing;
mod trace;
mod validation;
mod verify;
mod view;
