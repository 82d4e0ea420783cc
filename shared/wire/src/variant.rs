//! The stack's iceoryx2 service variant: `ipc::Service` with two changes:
//! sending a sample allocates nothing in the loop (below), and the event
//! that wakes a receiver is a futex doorbell ([`crate::doorbell`]), not a
//! Unix datagram socket.
//!
//! iceoryx2 0.10 gives every loaned sample a small reference-counted shared
//! state (`ChunkMutSharedState`), created with the variant's
//! `ArcThreadSafetyPolicy`; `ipc::Service`'s is an `Rc`, one heap
//! allocation per send. Here it is [`Recycled`]: the same single-threaded
//! count, in a block taken from a per-thread free list and given back to it
//! when the last reference goes, so after the first send (or
//! [`crate::Pub::warm`]) no send calls the allocator. Everything else is
//! `ipc::Service`'s. The doorbell changes the layout of a listener's event
//! segment, so the layout tag names it: a process built with another event
//! mechanism is refused, not misread.

use core::alloc::Layout;
use core::cell::{Cell, RefCell};
use core::fmt::{self, Debug};
use core::ops::Deref;
use core::ptr::NonNull;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::*;

/// The service variant every process of the stack uses.
#[derive(Debug, Clone)]
pub struct Slosh {}

impl iceoryx2::service::Service for Slosh {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = crate::doorbell::Doorbell;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = Recycled<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<Slosh> for Slosh {}

/// A single-threaded reference count in a recycled block.
pub struct Recycled<T> {
    block: NonNull<Block<T>>,
}

struct Block<T> {
    count: Cell<usize>,
    value: T,
}

/// Block sizes kept, and blocks kept per size (a process loans a handful
/// of samples at a time; more than this are freed).
const CLASSES: usize = 8;
const PER_CLASS: usize = 32;

struct FreeLists {
    layout: [Option<Layout>; CLASSES],
    blocks: [[*mut u8; PER_CLASS]; CLASSES],
    len: [usize; CLASSES],
}

impl FreeLists {
    const EMPTY: Self = Self {
        layout: [None; CLASSES],
        blocks: [[core::ptr::null_mut(); PER_CLASS]; CLASSES],
        len: [0; CLASSES],
    };

    fn pop(&mut self, l: Layout) -> Option<*mut u8> {
        let c = self.layout.iter().position(|x| *x == Some(l))?;
        if self.len[c] == 0 {
            return None;
        }
        self.len[c] -= 1;
        Some(self.blocks[c][self.len[c]])
    }

    /// Keep `p`; false if there is no room (the caller frees it).
    fn push(&mut self, l: Layout, p: *mut u8) -> bool {
        let c = match self.layout.iter().position(|x| *x == Some(l)) {
            Some(c) => c,
            None => match self.layout.iter().position(Option::is_none) {
                Some(c) => {
                    self.layout[c] = Some(l);
                    c
                }
                None => return false,
            },
        };
        if self.len[c] == PER_CLASS {
            return false;
        }
        self.blocks[c][self.len[c]] = p;
        self.len[c] += 1;
        true
    }
}

impl Drop for FreeLists {
    fn drop(&mut self) {
        for c in 0..CLASSES {
            if let Some(l) = self.layout[c] {
                for &p in &self.blocks[c][..self.len[c]] {
                    // SAFETY: every kept block was allocated with `l`.
                    unsafe { std::alloc::dealloc(p, l) };
                }
            }
        }
    }
}

std::thread_local! {
    static FREE: RefCell<FreeLists> = const { RefCell::new(FreeLists::EMPTY) };
}

impl<T> Recycled<T> {
    fn take_block() -> Option<NonNull<Block<T>>> {
        let l = Layout::new::<Block<T>>();
        let kept = FREE.try_with(|f| f.borrow_mut().pop(l)).ok().flatten();
        // SAFETY: Block<T> is never zero-sized (it holds the count).
        let p = kept.unwrap_or_else(|| unsafe { std::alloc::alloc(l) });
        NonNull::new(p.cast())
    }

    fn give_back(block: NonNull<Block<T>>) {
        let l = Layout::new::<Block<T>>();
        let p = block.as_ptr().cast::<u8>();
        let kept = FREE
            .try_with(|f| f.borrow_mut().push(l, p))
            .unwrap_or(false);
        if !kept {
            // SAFETY: allocated with `l` in take_block.
            unsafe { std::alloc::dealloc(p, l) };
        }
    }

    fn block(&self) -> &Block<T> {
        // SAFETY: the block lives while a reference (self) counts it.
        unsafe { self.block.as_ref() }
    }
}

impl<T> Clone for Recycled<T> {
    fn clone(&self) -> Self {
        let b = self.block();
        b.count.set(b.count.get() + 1);
        Self { block: self.block }
    }
}

impl<T> Drop for Recycled<T> {
    fn drop(&mut self) {
        let b = self.block();
        let n = b.count.get() - 1;
        b.count.set(n);
        if n == 0 {
            // SAFETY: the last reference: the value is dropped once, then
            // the block is free (dropping it may drop other Recycled, so no
            // free list is borrowed meanwhile).
            unsafe { core::ptr::drop_in_place(&raw mut (*self.block.as_ptr()).value) };
            Self::give_back(self.block);
        }
    }
}

impl<T: Debug> Debug for Recycled<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("Recycled")
            .field(&self.block().value)
            .finish()
    }
}

impl<T: Send + Debug + Abandonable> Abandonable for Recycled<T> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // As iceoryx2's SingleThreaded: the only reference abandons the
        // value (the block is leaked with it), another one just uncounts.
        let this = unsafe { this.as_ref() };
        let b = this.block();
        if b.count.get() == 1 {
            unsafe { T::abandon_in_place(NonNull::from(&b.value)) };
        } else {
            b.count.set(b.count.get() - 1);
        }
    }
}

/// Access to a [`Recycled`]'s value.
pub struct Guard<'a, T>(&'a T);

impl<T> Deref for Guard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.0
    }
}

impl<'a, T: Send + Abandonable> LockGuard<'a, T> for Guard<'a, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for Recycled<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let block = Self::take_block().ok_or(ArcSyncPolicyCreationError::InsufficientResources)?;
        // SAFETY: a fresh or free block of Block<T>'s layout.
        unsafe {
            block.as_ptr().write(Block {
                count: Cell::new(1),
                value,
            })
        };
        Ok(Self { block })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        Guard(&self.block().value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::rc::Rc;

    #[derive(Debug)]
    struct Counted(Rc<Cell<u32>>);
    impl Drop for Counted {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }
    impl Abandonable for Counted {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }
    // SAFETY (test only): never sent across threads.
    unsafe impl Send for Counted {}

    #[derive(Debug, PartialEq)]
    struct Plain<T>(T);
    impl<T> Abandonable for Plain<T> {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }

    #[test]
    fn the_value_drops_once_with_the_last_reference_and_its_block_is_reused() {
        let drops = Rc::new(Cell::new(0));
        let a = Recycled::new(Counted(drops.clone())).unwrap();
        let first = a.block;
        let b = a.clone();
        drop(a);
        assert_eq!(drops.get(), 0, "dropped while a clone lives");
        assert_eq!((*b.lock()).0.get(), 0);
        drop(b);
        assert_eq!(drops.get(), 1, "not dropped exactly once");
        let c = Recycled::new(Counted(drops.clone())).unwrap();
        assert_eq!(
            c.block.cast::<u8>(),
            first.cast::<u8>(),
            "the block was not reused"
        );
        drop(c);
        assert_eq!(drops.get(), 2);
    }

    #[test]
    fn blocks_beyond_the_kept_number_are_freed_and_sizes_are_kept_apart() {
        let many: Vec<_> = (0..PER_CLASS + 5)
            .map(|i| Recycled::new(Plain([i as u64; 3])).unwrap())
            .collect();
        for (i, r) in many.iter().enumerate() {
            assert_eq!(*r.lock(), Plain([i as u64; 3]));
        }
        drop(many);
        let small = Recycled::new(Plain(7u8)).unwrap();
        assert_eq!(*small.lock(), Plain(7));
        let big = Recycled::new(Plain([9u64; 3])).unwrap();
        assert_eq!(*big.lock(), Plain([9; 3]));
    }
}
