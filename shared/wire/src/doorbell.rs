//! The loop's event mechanism: a futex word in shared memory (issue 26).
//!
//! iceoryx2 0.10's `ipc` event is a Unix datagram socket: a notify is a
//! `sendto`, a wait an `epoll_wait` plus a `recvfrom` to drain, and a
//! deadline needs a timerfd (epoll rounds its timeout up to whole
//! milliseconds). Here each listener's event state carries a [`Bell`]: a
//! counter the notifier increments and wakes with `FUTEX_WAKE`, and the
//! count its listener has taken. A stage waits on the bells of all its
//! sources at once with one `futex_waitv` (Linux ≥ 5.16) and an absolute
//! CLOCK_MONOTONIC deadline (`slosh_node::wait`): one syscall to sleep,
//! one to wake, nothing to drain.
//!
//! iceoryx2's part is unchanged: its event state (which event ids fired)
//! and its "notified, not yet collected" flag, which spares a notifier the
//! syscall while its last notification is still pending. The bell lives in
//! the listener's own shared-memory segment, so iceoryx2 creates, maps and
//! removes it, also after a crash.

use core::fmt::Debug;
use core::mem::MaybeUninit;
use core::ptr::NonNull;
use core::sync::atomic::{AtomicU32, Ordering};
use core::time::Duration;
use std::sync::Mutex;

use iceoryx2::port::listener::Listener;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_bb_lock_free::mpmc::counting_bit_set::RelocatableCountingBitSet;
use iceoryx2_cal::dynamic_storage::{posix_shared_memory, DynamicStorage};
use iceoryx2_cal::event::common::EventImpl;
use iceoryx2_cal::event::event_state::EventState;
use iceoryx2_cal::event::trigger::{Configuration, HandlerInterface, State, WaiterInterface};
use iceoryx2_cal::event::{
    FileName, ListenerCreateError, ListenerWaitError, NotifierNotifyError, NotifierOpenError, Path,
};
use iceoryx2_cal::named_concept::{NamedConceptPathHintRemoveError, NamedConceptRemoveError};
use rustix::thread::futex;

/// The event concept of the [`crate::Slosh`] variant.
pub type Doorbell = EventImpl<
    RelocatableCountingBitSet,
    Bell,
    posix_shared_memory::Storage<State<RelocatableCountingBitSet, Bell>>,
    Ring,
    Door,
>;

/// One listener's doorbell, in its shared-memory segment.
#[derive(Debug)]
#[repr(C)]
pub struct Bell {
    /// Rings so far (wrapping); the futex word.
    rung: AtomicU32,
    /// Rings the listener has taken (written by the listener's process only).
    seen: AtomicU32,
}

// SAFETY: two u32 atomics, the same layout in every process.
unsafe impl ZeroCopySend for Bell {}

impl Bell {
    /// The futex word.
    pub fn word(&self) -> &AtomicU32 {
        &self.rung
    }

    /// The count taken so far: a wait sleeps while the word still holds it.
    pub fn seen(&self) -> u32 {
        self.seen.load(Ordering::Relaxed)
    }

    /// Take the rings since the last take; true if there were any.
    #[inline]
    pub fn take(&self) -> bool {
        let now = self.rung.load(Ordering::Acquire);
        if now == self.seen.load(Ordering::Relaxed) {
            return false;
        }
        self.seen.store(now, Ordering::Relaxed);
        true
    }

    fn ring(&self) -> rustix::io::Result<usize> {
        self.rung.fetch_add(1, Ordering::Release);
        // Shared (not PRIVATE): the waiter is another process.
        futex::wake(&self.rung, futex::Flags::empty(), 1)
    }
}

/// The notifier's side: a pointer to the listener's bell, valid while the
/// notifier holds the listener's segment open (iceoryx2 keeps it mapped).
#[derive(Debug)]
pub struct Ring {
    bell: NonNull<Bell>,
}

// SAFETY: the bell is atomics in shared memory, used only through &.
unsafe impl Send for Ring {}
unsafe impl Sync for Ring {}

impl Abandonable for Ring {
    unsafe fn abandon_in_place(_this: NonNull<Self>) {}
}

impl<E: EventState, S: DynamicStorage<State<E, Bell>>> HandlerInterface<E, Bell, S> for Ring {
    fn open(
        _name: &FileName,
        _config: &Configuration,
        mgmt: &Bell,
    ) -> Result<Self, NotifierOpenError> {
        Ok(Self {
            bell: NonNull::from(mgmt),
        })
    }

    fn notify(&self) -> Result<(), NotifierNotifyError> {
        // SAFETY: see Ring.
        match unsafe { self.bell.as_ref() }.ring() {
            Ok(_) => Ok(()),
            Err(_) => Err(NotifierNotifyError::InternalFailure),
        }
    }
}

/// The listener's side.
#[derive(Debug)]
pub struct Door {
    bell: NonNull<Bell>,
    id: u128,
}

// SAFETY: as Ring; `seen` is written only by this process' waits.
unsafe impl Send for Door {}
unsafe impl Sync for Door {}

impl Abandonable for Door {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        forget(unsafe { this.as_ref() }.id);
    }
}

impl Drop for Door {
    fn drop(&mut self) {
        forget(self.id);
    }
}

impl Door {
    fn bell(&self) -> &Bell {
        // SAFETY: the bell is in this listener's segment, mapped while the
        // listener (which owns this Door) lives.
        unsafe { self.bell.as_ref() }
    }

    /// Sleep until a ring not yet taken, or `timeout`; take it.
    fn wait(&self, timeout: Option<Duration>) -> Result<(), ListenerWaitError> {
        let bell = self.bell();
        let ts = timeout.map(|t| futex::Timespec {
            tv_sec: t.as_secs() as _,
            tv_nsec: t.subsec_nanos() as _,
        });
        if bell.take() {
            return Ok(());
        }
        match futex::wait(bell.word(), futex::Flags::empty(), bell.seen(), ts.as_ref()) {
            Ok(()) | Err(rustix::io::Errno::AGAIN) | Err(rustix::io::Errno::TIMEDOUT) => {
                bell.take();
                Ok(())
            }
            Err(rustix::io::Errno::INTR) => Err(ListenerWaitError::InterruptSignal),
            Err(_) => Err(ListenerWaitError::InternalFailure),
        }
    }
}

impl<E: EventState, S: DynamicStorage<State<E, Bell>>> WaiterInterface<E, Bell, S> for Door {
    const IS_FILE_DESCRIPTOR_BASED: bool = false;

    unsafe fn remove(
        _name: &FileName,
        _config: &Configuration,
    ) -> Result<bool, NamedConceptRemoveError> {
        // The bell is in the storage iceoryx2 removes itself.
        Ok(true)
    }

    fn remove_path_hint(_value: &Path) -> Result<(), NamedConceptPathHintRemoveError> {
        Ok(())
    }

    fn create(
        name: &FileName,
        _config: &Configuration,
        mgmt: &mut MaybeUninit<Bell>,
    ) -> Result<Self, ListenerCreateError> {
        let bell = NonNull::from(mgmt.write(Bell {
            rung: AtomicU32::new(0),
            seen: AtomicU32::new(0),
        }));
        // iceoryx2 names a listener's event segment by its id, in decimal.
        let id = name
            .to_string()
            .parse::<u128>()
            .map_err(|_| ListenerCreateError::InternalFailure)?;
        let mut doors = DOORS
            .lock()
            .map_err(|_| ListenerCreateError::InternalFailure)?;
        doors.push((id, bell.as_ptr() as usize));
        Ok(Self { bell, id })
    }

    // The wait (slosh_node's, or iceoryx2's below) takes the rings; there
    // is no buffer to drain.
    fn try_wait(&self) -> Result<(), ListenerWaitError> {
        Ok(())
    }

    fn empty_buffer(&self) -> Result<(), ListenerWaitError> {
        Ok(())
    }

    fn timed_wait(&self, timeout: Duration) -> Result<(), ListenerWaitError> {
        self.wait(Some(timeout))
    }

    fn blocking_wait(&self) -> Result<(), ListenerWaitError> {
        self.wait(None)
    }
}

/// The bells of this process' listeners, by listener id (the address as
/// usize: the registry is shared between threads).
static DOORS: Mutex<Vec<(u128, usize)>> = Mutex::new(Vec::new());

fn forget(id: u128) {
    if let Ok(mut d) = DOORS.lock() {
        d.retain(|(i, _)| *i != id);
    }
}

/// The bell of a listener of this process, valid while the listener lives
/// (off the real-time path: it locks the registry).
pub fn bell_of(l: &Listener<crate::Slosh>) -> Option<NonNull<Bell>> {
    let id = l.id().value();
    let doors = DOORS.lock().ok()?;
    let p = doors.iter().find(|(i, _)| *i == id)?.1;
    NonNull::new(p as *mut Bell)
}
