//! WaitSet set-up with the process' errors: every service waits the same
//! way (listeners, deadlines, intervals, the wake-up timer) and a failure
//! reads `waitset: <iceoryx2's reason>` everywhere.

use core::fmt::{Debug, Display};
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSet, WaitSetGuard};
use slosh_wire::services::{Sub, Topical};

use crate::ProcError;

/// The WaitSet every process blocks on.
pub type Waits = WaitSet<ipc::Service>;

/// A WaitSet failure as a process failure.
pub fn failed(e: impl Display) -> ProcError {
    ProcError::Failed(format!("waitset: {e}"))
}

/// A new WaitSet.
pub fn new() -> Result<Waits, ProcError> {
    WaitSetBuilder::new()
        .create::<ipc::Service>()
        .map_err(failed)
}

/// Wake when `a` (a listener, a timer) signals.
pub fn on<'w, 'a, T: SynchronousMultiplexing + Debug + ?Sized>(
    ws: &'w Waits,
    a: &'a T,
) -> Result<WaitSetGuard<'w, 'a, ipc::Service>, ProcError> {
    ws.attach_notification(a).map_err(failed)
}

/// Wake when `a` signals, or when it has been silent for `deadline`.
pub fn on_or_after<'w, 'a, T: SynchronousMultiplexing + Debug + ?Sized>(
    ws: &'w Waits,
    a: &'a T,
    deadline: Duration,
) -> Result<WaitSetGuard<'w, 'a, ipc::Service>, ProcError> {
    ws.attach_deadline(a, deadline).map_err(failed)
}

/// Wake every `interval`.
pub fn every(
    ws: &Waits,
    interval: Duration,
) -> Result<WaitSetGuard<'_, 'static, ipc::Service>, ProcError> {
    ws.attach_interval(interval).map_err(failed)
}

/// The listener of a subscription opened with one (every loop topic is).
pub fn listener<T: Topical>(sub: &Sub<T>) -> Result<&Listener<ipc::Service>, ProcError> {
    sub.listener()
        .ok_or_else(|| ProcError::Failed(format!("{:?}: subscribed without a listener", T::TOPIC)))
}
