//! The EtherCAT bridge's cycle (exchange, checks, set-point, liquid
//! model) allocates nothing on the thread that runs it: counted with a
//! per-thread counting allocator over 1000 cycles against the in-process
//! drive (its own thread is not counted).
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use slosh_bridge::ethercat::{EthercatBridge, EthercatConfig, Link, Setup};
use slosh_bridge::Bridge;
use slosh_drive_sim::link::{Clock, InProcess};
use slosh_drive_sim::{DriveSim, Identity, Mechanics};
use slosh_model::{Input, Params};

struct Counting;
static N: AtomicU64 = AtomicU64::new(0);
thread_local! { static ON: std::cell::Cell<bool> = const { std::cell::Cell::new(false) }; }
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ON.with(|o| o.get()) {
            N.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static A: Counting = Counting;

#[test]
fn a_thousand_cycles_allocate_nothing_on_the_cycle_thread() {
    let params = Params::from_config(&Default::default()).unwrap();
    let cfg: EthercatConfig = toml::from_str("interface = \"x\"\npulses_per_rev = 1048576\ntravel_per_rev = 0.1\nsoft_limits = [-1.0, 1.0]\nexchange_timeout_us = 5000\n").unwrap();
    let sim = Arc::new(Mutex::new(DriveSim::new(
        Identity::R88D_KN04H_ECT,
        Mechanics::default(),
        params,
    )));
    let clock = Clock::start();
    let s = sim.clone();
    let link = Link::InProcess(Box::new(move |tx, rx| {
        Box::new(InProcess::start(tx, rx, s, clock))
    }));
    let setup = Setup {
        params,
        start: [0.0, 0.0],
        dt: 1e-3,
        substeps: 4,
        u_bound: 10.0,
        moves_y: false,
    };
    let mut b = Bridge::new(Box::new(EthercatBridge::new(cfg, setup, link)));
    b.prepare().unwrap();
    b.enable().unwrap();
    for k in 0..100 {
        b.measure();
        b.apply(k, Input::new(0.0, 0.0));
    }
    ON.with(|o| o.set(true));
    for k in 100..1100 {
        b.measure();
        b.apply(k, Input::new(0.0, 0.0));
    }
    ON.with(|o| o.set(false));
    assert_eq!(N.load(Ordering::Relaxed), 0, "allocations in 1000 cycles");
    assert!(b.fault().is_none(), "{:?}", b.fault());
}
