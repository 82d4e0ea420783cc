//! The ports a process holds: a topic's sending and receiving side, and
//! its membership in a running stack (Status out, Control in).

use super::*;

/// Sending side of a topic: publisher plus notifier.
pub struct Pub<T: Topical> {
    pub(super) publisher: Publisher<Slosh, T, ()>,
    pub(super) notifier: Notifier<Slosh>,
    pub(super) _ps: pubsub_pf::PortFactory<Slosh, T, ()>,
    pub(super) _ev: event_pf::PortFactory<Slosh>,
}

impl<T: Topical> Pub<T> {
    /// Write `value` into a shared-memory chunk, deliver it, wake the
    /// listeners. Allocation-free.
    #[inline]
    pub fn send(&self, value: T) -> Result<(), SendError> {
        let sample = self.publisher.loan_uninit().map_err(SendError::Loan)?;
        sample
            .write_payload(value)
            .send()
            .map_err(SendError::Send)?;
        self.notifier.notify().map_err(SendError::Notify)?;
        Ok(())
    }

    /// Before the loop: connect to the subscribers and listeners there are
    /// (a send connects new ones first, allocating their connection), and loan a
    /// chunk and return it unsent, so that the sample's shared state is a
    /// recycled block (see [`crate::variant`]). Then the loop's sends
    /// allocate nothing until another subscriber appears (a swap's
    /// controller, a live view).
    pub fn warm(&self) {
        let _ = self.publisher.update_connections();
        // The notifier, too, connects to new listeners at its next notify.
        let _ = self.notifier.update_connections();
        drop(self.publisher.loan_uninit());
    }

    /// Deliver the history to subscribers that appeared since the last send
    /// (iceoryx2 connects new subscribers lazily, on the publisher's side).
    pub fn update_connections(&self) {
        let _ = self.publisher.update_connections();
    }
}

/// Receiving side of a topic: subscriber plus listener.
pub struct Sub<T: Topical> {
    pub(super) subscriber: Subscriber<Slosh, T, ()>,
    pub(super) listener: Option<Listener<Slosh>>,
    pub(super) _ps: pubsub_pf::PortFactory<Slosh, T, ()>,
    pub(super) _ev: event_pf::PortFactory<Slosh>,
}

impl<T: Topical> Sub<T> {
    /// Before the loop: connect to the publishers there are (a receive
    /// connects new ones first, allocating their connection).
    pub fn warm(&self) {
        let _ = self.subscriber.update_connections();
    }

    /// The listener to wait on (None for a quiet subscriber).
    pub fn listener(&self) -> Option<&Listener<Slosh>> {
        self.listener.as_ref()
    }

    /// Consume pending notifications (must be done on every wake-up, or the
    /// wait wakes again at once).
    #[inline]
    pub fn clear_events(&self) {
        if let Some(l) = &self.listener {
            let _ = l.try_wait(|_| {});
        }
    }

    /// The next received sample, copied out of shared memory.
    #[inline]
    pub fn next(&self) -> Option<T> {
        match self.subscriber.receive() {
            Ok(Some(s)) => Some(*s.payload()),
            _ => None,
        }
    }

    /// The newest pending sample; older pending ones are dropped.
    #[inline]
    pub fn latest(&self) -> Option<T> {
        let mut last = None;
        while let Some(v) = self.next() {
            last = Some(v);
        }
        last
    }

    /// The next sample, left in shared memory (zero-copy; for the large
    /// trajectory, held for the whole run).
    pub fn next_in_place(&self) -> Option<Sample<Slosh, T, ()>> {
        self.subscriber.receive().ok().flatten()
    }
}

impl Pub<TrajectorySample> {
    /// Publish a trajectory written straight into the shared-memory chunk
    /// (it is ~180 kB: no copy through the stack).
    pub fn send_trajectory(
        &self,
        seq: u64,
        switch_cycle: u64,
        request: u64,
        trajectory: &Trajectory,
    ) -> Result<(), SendError> {
        let mut sample = self.publisher.loan_uninit().map_err(SendError::Loan)?;
        let p = sample.payload_mut().as_mut_ptr();
        // SAFETY: p points to a loaned, properly aligned chunk of
        // size_of::<TrajectorySample>(); every field is written before
        // assume_init, Trajectory is Copy POD.
        let sample = unsafe {
            core::ptr::addr_of_mut!((*p).seq).write(seq);
            core::ptr::addr_of_mut!((*p).published_ns).write(crate::stamp::now_ns());
            core::ptr::addr_of_mut!((*p).switch_cycle).write(switch_cycle);
            core::ptr::addr_of_mut!((*p).request).write(request);
            core::ptr::addr_of_mut!((*p).trajectory).copy_from_nonoverlapping(trajectory, 1);
            sample.assume_init()
        };
        sample.send().map_err(SendError::Send)?;
        self.notifier.notify().map_err(SendError::Notify)?;
        Ok(())
    }
}

/// A process' membership in a running stack: its node, its Status publisher
/// and its Control subscriber.
pub struct Member {
    pub(super) stack: Stack,
    pub(super) status: Pub<Status>,
    pub(super) control: Sub<Control>,
    pub(super) kind: ProcessKind,
    pub(super) id: u32,
    pub(super) seq: core::cell::Cell<u64>,
    pub(super) pid: u32,
}

impl Member {
    /// Join `run` as `kind` (controller `id`, else 0).
    pub fn join(run: &RunName, kind: ProcessKind, id: u32) -> Result<Self, WireError> {
        let node_name = if id == 0 {
            kind.name().to_string()
        } else {
            format!("{}-{id}", kind.name())
        };
        let stack = Stack::join(run, &node_name)?;
        let status = stack.publisher::<Status>()?;
        let control = stack.subscriber::<Control>()?;
        Ok(Self {
            stack,
            status,
            control,
            kind,
            id,
            seq: core::cell::Cell::new(0),
            pid: std::process::id(),
        })
    }

    /// The stack (to open the process' own topics).
    pub fn stack(&self) -> &Stack {
        &self.stack
    }

    /// This process' kind.
    pub fn kind(&self) -> ProcessKind {
        self.kind
    }

    /// The Control subscriber (its listener is in every loop's wait).
    pub fn control(&self) -> &Sub<Control> {
        &self.control
    }

    /// Warm the Status publisher and the Control subscriber (see
    /// [`Pub::warm`], [`Sub::warm`]).
    pub fn warm(&self) {
        self.status.warm();
        self.control.warm();
    }

    /// Publish a step of this process' life cycle.
    pub fn status(&self, life: Life, cycles: u64, last_seq: u64) {
        self.report(Status {
            state: life.code(),
            id: self.id,
            cycles,
            last_seq,
            ..Default::default()
        });
    }

    /// Publish `s` with this process' seq, stamp, kind and pid filled in.
    pub fn report(&self, s: Status) {
        self.seq.set(self.seq.get() + 1);
        let _ = self.status.send(Status {
            seq: self.seq.get(),
            stamp_ns: crate::stamp::now_ns(),
            process: self.kind as u32,
            pid: self.pid,
            ..s
        });
    }

    /// This process' controller id (0 for others).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Next pending Control sample addressed to this process (target 0 or
    /// its kind); consumes the listener's notifications.
    pub fn next_control(&self) -> Option<Control> {
        self.control.clear_events();
        while let Some(c) = self.control.next() {
            // A STOP to one controller carries its id in `arg`.
            let other_controller = c.kind == control_kind::STOP
                && c.target == ProcessKind::Controller as u32
                && c.arg != 0
                && c.arg != self.id as u64;
            if (c.target == 0 || c.target == self.kind as u32) && !other_controller {
                return Some(c);
            }
        }
        None
    }

    /// Drain the pending Control samples addressed to this process; true if
    /// one of them was STOP (for processes that act on nothing else).
    pub fn stop_requested(&self) -> bool {
        let mut stop = false;
        while let Some(c) = self.next_control() {
            stop |= c.kind == control_kind::STOP;
        }
        stop
    }
}
