//! Heap allocations of the per-cycle operations, counted with the counting
//! global allocator. Receiving, notifying and blocking on a listener do not
//! allocate. iceoryx2 0.10 itself allocates a little per cycle, and this
//! test pins how much so that a change shows: one small Arc per loaned
//! sample (the sample's shared state, `ChunkMutSharedState::new`) and the
//! triggered-fd vectors of every WaitSet wake-up.

use std::time::Duration;

use iceoryx2::prelude::*;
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
        let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
        let g = ws.attach_notification(sub.listener().unwrap()).unwrap();
        // Warm up: first sends connect the ports (allocates, once).
        for _ in 0..3 {
            publ.send(Measurement::default()).unwrap();
            sub.clear_events();
            while sub.next().is_some() {}
        }
        let n = 200u64;
        let (mut send, mut receive) = (0, 0);
        let mut listener_wait = 0;
        let mut waitset_wait = 0;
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
            let b0 = allocations();
            ws.wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&g) {
                        sub.clear_events();
                    }
                    CallbackProgression::Continue
                },
                Duration::from_secs(1),
            )
            .unwrap();
            waitset_wait += allocations() - b0;
            while sub.next().is_some() {}
        }
        let per = |v: u64| v as f64 / n as f64;
        eprintln!(
            "allocations per cycle: send {}, receive {}, listener wait {}, WaitSet wait {}",
            per(send),
            per(receive),
            per(listener_wait),
            per(waitset_wait)
        );
        assert_eq!(receive, 0, "receive allocated");
        assert_eq!(listener_wait, 0, "blocking on a listener allocated");
        assert!(
            send <= n,
            "more than the loaned sample's Arc per send: {send}"
        );
        assert!(
            waitset_wait <= 3 * n,
            "WaitSet allocates more than before: {waitset_wait}"
        );
    }
    assert!(release_run(&r).unwrap(), "a node of the run is still alive");
}
