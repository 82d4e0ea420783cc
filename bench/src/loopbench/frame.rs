//! The one sample that goes round the benchmark's loop: every stage fills
//! its part (the wire's own Measurement, Estimate, Command and Actuation),
//! so each hop carries the same fixed-size bytes on every transport.

use iceoryx2::prelude::ZeroCopySend;
use slosh_wire::{Actuation, Command, Estimate, Measurement};

/// [`Frame::flags`]: the stages end their loop.
pub const STOP: u64 = 1;
/// [`Frame::flags`]: the stages start a new move (rebuilt at the start).
pub const RESET: u64 = 2;

/// One cycle of the loop, plant → eso → controller → safety → plant.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("slosh_bench::Frame")]
pub struct Frame {
    /// Cycle of the current move.
    pub seq: u64,
    /// [`STOP`], [`RESET`] or 0.
    pub flags: u64,
    /// Filled by the plant (with the previous cycle's actuation in `a`).
    pub m: Measurement,
    /// Filled by the observer.
    pub e: Estimate,
    /// Filled by the controller.
    pub c: Command,
    /// Filled by the safety filter.
    pub a: Actuation,
}

impl Frame {
    /// The frame's bytes (what a socket carries).
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: Frame is repr(C), Copy, made of the wire's padding-free
        // samples and u64s (no implicit padding, every byte initialised).
        unsafe {
            core::slice::from_raw_parts(
                (self as *const Frame).cast::<u8>(),
                core::mem::size_of::<Frame>(),
            )
        }
    }

    /// The frame's bytes, to read into.
    pub fn as_bytes_mut(&mut self) -> &mut [u8] {
        // SAFETY: as in `as_bytes`; every bit pattern is a valid Frame
        // (integers and floats only).
        unsafe {
            core::slice::from_raw_parts_mut(
                (self as *mut Frame).cast::<u8>(),
                core::mem::size_of::<Frame>(),
            )
        }
    }
}
