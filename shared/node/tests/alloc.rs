//! Heap allocations of the per-cycle operations, counted with the counting
//! global allocator: sending, receiving, notifying and the loops' wait
//! (`slosh_node::wait`) allocate nothing. With `ipc::Service` a send
//! allocates the sample's shared state (an Rc, `ChunkMutSharedState::new`);
//! the stack's variant recycles it (slosh_wire::variant). (iceoryx2's
//! WaitSet, which allocated on every wake-up, cannot wait on the stack's
//! futex doorbells at all: it needs file descriptors.)

use std::time::Duration;

use slosh_node::alloc::{allocations, Counting};
use slosh_wire::*;

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn per_cycle_operations_do_not_allocate() {
    let r = RunName::new(&format!("w{}-alloc", std::process::id())).unwrap();
    {
        let a = Stack::join(&r, "a").unwrap();
        let b = Stack::join(&r, "b").unwrap();
        let sub = b.subscriber::<Measurement>().unwrap();
        let publ = a.publisher::<Measurement>().unwrap();
        // Warm up: first sends connect the ports (allocates, once).
        for _ in 0..3 {
            publ.send(Measurement::default()).unwrap();
            sub.clear_events();
            while sub.next().is_some() {}
        }
        let n = 200u64;
        let (mut send, mut receive) = (0, 0);
        let mut listener_wait = 0;
        let mut our_wait = 0;
        let mut wait = slosh_node::wait::Wait::new().unwrap();
        let on = wait.on(&sub).unwrap();
        for k in 0..n {
            let a0 = allocations();
            publ.send(Measurement {
                seq: k,
                ..Default::default()
            })
            .unwrap();
            let a1 = allocations();
            let mut got = 0;
            let _ = sub
                .listener()
                .unwrap()
                .timed_wait(|_| got += 1, Duration::from_secs(1));
            let a2 = allocations();
            assert_eq!(sub.next().map(|m| m.seq), Some(k));
            let a3 = allocations();
            send += a1 - a0;
            receive += a3 - a2;
            listener_wait += a2 - a1;
            publ.send(Measurement {
                seq: k,
                ..Default::default()
            })
            .unwrap();
            publ.send(Measurement {
                seq: k,
                ..Default::default()
            })
            .unwrap();
            let c0 = allocations();
            let woke = wait
                .until(Some(slosh_node::clock::now_ns() + 1_000_000_000))
                .unwrap();
            assert!(woke.has(on), "the notification did not end the wait");
            sub.clear_events();
            our_wait += allocations() - c0;
            while sub.next().is_some() {}
        }
        let per = |v: u64| v as f64 / n as f64;
        eprintln!(
            "allocations per cycle: send {}, receive {}, listener wait {}, wait {}",
            per(send),
            per(receive),
            per(listener_wait),
            per(our_wait)
        );
        assert_eq!(our_wait, 0, "the loops' wait allocated");
        assert_eq!(receive, 0, "receive allocated");
        assert_eq!(listener_wait, 0, "blocking on a listener allocated");
        assert_eq!(send, 0, "a send allocated");
    }
    assert!(release_run(&r).unwrap(), "a node of the run is still alive");
}
