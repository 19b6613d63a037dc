//! Loaning a frame sample, for the medium's loops, its port workers and the host agent.

use anyhow::Result;
use iceoryx2::port::publisher::Publisher;
use shared::ipc::Service;
use shared::wire::Frame;

/// A frame sample to fill, without first writing all 17 KB of it: sensing writes the
/// header and the valid entries, and readers never look past the counts.
pub fn loan_frame(
    frames: &Publisher<Service, Frame, ()>,
) -> Result<iceoryx2::sample_mut::SampleMut<Service, Frame, ()>> {
    let sample = frames.loan_uninit()?;
    // SAFETY: a chunk is shared memory, zeroed by the OS when mapped and since holding
    // earlier frames; every bit pattern is a valid `Frame` (numbers and byte arrays only).
    Ok(unsafe { sample.assume_init() })
}
