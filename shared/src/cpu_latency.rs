//! The kernel's CPU wake-up latency target (PM QoS, `/dev/cpu_dma_latency`), held at a
//! value for as long as a [`CpuLatency`] lives: the kernel keeps it while the device is
//! open and drops it when the file is closed, however the process ends. At 0, idle CPUs
//! poll instead of halting, so a thread woken on one starts at once; in a VM a halted
//! CPU is woken through the hypervisor, which is most of a lockstep tick split over two
//! hosts (measured: BENCHMARKS.md, part 8). Costs a busy core per idle CPU while held.

use std::io::{Read, Write};

/// The device.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// The largest target the kernel takes, µs (an `s32`).
pub const MAX_US: u32 = i32::MAX as u32;

/// A held target; dropping it gives it back.
#[derive(Debug)]
pub struct CpuLatency {
    _file: std::fs::File,
}

/// Why a target could not be held.
#[derive(Debug, thiserror::Error)]
#[error("{DEVICE}: {0} (holding a CPU latency target needs write access to it, e.g. root)")]
pub struct CpuLatencyError(#[source] std::io::Error);

impl CpuLatency {
    /// Holds the target at `us` µs.
    pub fn hold(us: u32) -> Result<Self, CpuLatencyError> {
        let value = i32::try_from(us).map_err(|_| {
            CpuLatencyError(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{us} µs is above the largest target, {MAX_US}"),
            ))
        })?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(DEVICE)
            .map_err(CpuLatencyError)?;
        file.write_all(&value.to_ne_bytes())
            .map_err(CpuLatencyError)?;
        Ok(Self { _file: file })
    }
}

/// The target in force now (the smallest any process holds), µs.
pub fn current() -> std::io::Result<u32> {
    let mut b = [0u8; 4];
    std::fs::File::open(DEVICE)?.read_exact(&mut b)?;
    Ok(i32::from_ne_bytes(b).max(0) as u32)
}
