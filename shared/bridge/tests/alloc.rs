//! The EtherCAT bridge's cycle allocates nothing: against the in-process
//! drive, nothing on the thread that runs the cycle (exchange, checks,
//! set-point, liquid model); over a veth pair, nothing on the cycle's
//! thread nor on the raw transport's two exchange threads, 1000 cycles
//! each. Not counted: async-io's reactor thread, which allocates about
//! twice per exchange for ethercrab's PDU timeout timer (docs/results.md).
mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use slosh_bridge::ethercat::{DriveReport, EthercatBridge, EthercatConfig, Link, Setup};
use slosh_bridge::Bridge;
use slosh_drive_sim::link::{Clock, InProcess};
use slosh_drive_sim::{DriveSim, Identity, Mechanics};
use slosh_model::{Input, Params};

use common::{ip, Veth};

struct Counting;
/// Allocations on the cycle's thread while it counts.
static ON_CYCLE: AtomicU64 = AtomicU64::new(0);
/// Allocations on the exchange threads while `ALL` is set.
static ON_ALL: AtomicU64 = AtomicU64::new(0);
static ALL: AtomicBool = AtomicBool::new(false);
/// Sizes of the first eight counted in `ON_ALL`, for the failure message.
static SIZES: [AtomicU64; 8] = [const { AtomicU64::new(0) }; 8];
thread_local! {
    static CYCLE: Cell<bool> = const { Cell::new(false) };
    static EXCHANGE: Cell<bool> = const { Cell::new(false) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if CYCLE.with(|o| o.get()) {
            ON_CYCLE.fetch_add(1, Ordering::Relaxed);
        }
        if ALL.load(Ordering::Relaxed) && EXCHANGE.with(|d| d.get()) {
            let i = ON_ALL.fetch_add(1, Ordering::Relaxed) as usize;
            if let Some(s) = SIZES.get(i) {
                s.store(l.size() as u64, Ordering::Relaxed);
            }
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static A: Counting = Counting;

/// The whole-process count needs the other test to be quiet.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

fn config(interface: &str) -> EthercatConfig {
    toml::from_str(&format!("interface = \"{interface}\"\npulses_per_rev = 1048576\ntravel_per_rev = 0.1\nsoft_limits = [-1.0, 1.0]\nexchange_timeout_us = 5000\n")).unwrap()
}

fn drive() -> Arc<Mutex<DriveSim>> {
    let params = Params::from_config(&Default::default()).unwrap();
    Arc::new(Mutex::new(DriveSim::new(
        Identity::R88D_KN04H_ECT,
        Mechanics::default(),
        params,
    )))
}

#[test]
fn a_thousand_cycles_allocate_nothing_on_the_cycle_thread() {
    let _one = one_at_a_time();
    let sim = drive();
    let clock = Clock::start();
    let s = sim.clone();
    let link = Link::InProcess(Box::new(move |tx, rx| {
        Box::new(InProcess::start(tx, rx, s, clock))
    }));
    let (n, _) = thousand_cycles(config("x"), link, false);
    assert_eq!(n, 0, "allocations in 1000 cycles");
}

#[test]
fn over_a_veth_pair_neither_the_cycle_nor_the_exchange_threads_allocate() {
    let _one = one_at_a_time();
    let veth = Veth::new("sla");
    let (host, far) = (veth.host.clone(), veth.far.clone());
    ip(&["link", "set", &host, "up"]);
    ip(&["link", "set", &far, "up"]);
    let sim = drive();
    let clock = Clock::start();
    let stop = Arc::new(AtomicBool::new(false));
    let server = {
        let (sim, stop, far) = (sim.clone(), stop.clone(), far.clone());
        std::thread::spawn(move || slosh_drive_sim::link::serve_interface(&far, sim, clock, &stop))
    };
    // The placement hook runs first on each exchange thread: it marks it.
    let link = Link::Interface {
        on_thread: Arc::new(|| {
            EXCHANGE.with(|e| e.set(true));
            Ok(())
        }),
    };
    let (n, report) = thousand_cycles(config(&host), link, true);
    stop.store(true, Ordering::Relaxed);
    server.join().unwrap().unwrap();
    let sizes: Vec<u64> = SIZES
        .iter()
        .map(|s| s.load(Ordering::Relaxed))
        .filter(|&s| s > 0)
        .collect();
    assert_eq!(n, 0, "allocations on the cycle thread in 1000 cycles");
    assert_eq!(
        ON_ALL.load(Ordering::Relaxed),
        0,
        "allocations on the exchange threads in 1000 cycles (sizes {sizes:?}); {report:?}"
    );
}

/// 100 cycles to settle, then 1000 counted (on the exchange threads too if
/// `all`); the cycle thread's count and the exchange counters.
fn thousand_cycles(cfg: EthercatConfig, link: Link, all: bool) -> (u64, Option<DriveReport>) {
    let params = Params::from_config(&Default::default()).unwrap();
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
        b.measure(Some(std::time::Duration::from_micros(50)));
        b.apply(k, Input::new(0.0, 0.0));
    }
    let n0 = ON_CYCLE.load(Ordering::Relaxed);
    CYCLE.with(|o| o.set(true));
    ALL.store(all, Ordering::Relaxed);
    for k in 100..1100 {
        b.measure(Some(std::time::Duration::from_micros(50)));
        b.apply(k, Input::new(0.0, 0.0));
        std::thread::sleep(std::time::Duration::from_micros(500));
    }
    ALL.store(false, Ordering::Relaxed);
    CYCLE.with(|o| o.set(false));
    assert!(b.fault().is_none(), "{:?}", b.fault());
    (ON_CYCLE.load(Ordering::Relaxed) - n0, b.status().drive)
}
