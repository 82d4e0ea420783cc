//! The per-cycle calls do not allocate (counted by a global allocator in
//! this test binary). clarabel's solve is counted separately: it is reused
//! with update_q/update_A/update_b, and this test records whether its
//! interior-point iterations allocate.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use slosh_control::chain::Chain;
use slosh_control::flatref::LinearRestToRest;
use slosh_control::make_controller;
use slosh_control::stages::{make_eso, make_plant};
use slosh_control::{CbfFilter, CbfForm, Law};
use slosh_model::Input;
use slosh_model::{Params, Reference};
use slosh_scenario::Scenario;

struct Counting;

thread_local! {
    // Per thread: the test harness allocates on other threads meanwhile.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn bump() {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let before = ALLOCS.with(|c| c.get());
    let r = f();
    (r, ALLOCS.with(|c| c.get()) - before)
}

#[test]
fn per_cycle_steps_do_not_allocate() {
    let toml = "start = { x = 0.0, y = 0.0 }\ngoal = { x = 4.0, y = 1.0 }\n[limits]\neta_max = 0.004\n[disturbance]\nsigma = 0.05\nmismatch = true\n";
    let s = Scenario::from_toml(toml, "alloc").unwrap();
    let p = Params::from_config(&s.model).unwrap();
    // Fast enough that the CBF acts (planned η̄ above 4 mm).
    let r = LinearRestToRest::new(&p, (0.0, 0.0), (4.0, 1.0), 3.0);
    let dt = 1e-3;
    let mut lmpc_allocs = 0;
    let mut qp_allocs = 0;
    let mut clips = 0;
    for law in Law::ALL {
        let mut axis = make_plant(&s, 1, &r).unwrap().axis;
        let mut eso = make_eso(&s).unwrap();
        let mut controller = make_controller(law, &s, &p).unwrap();
        let mut u_prev = Input::zeros();
        let mk = |f| {
            CbfFilter::new(f, &s.cbf, &s.limits, &p)
                .unwrap()
                .with_eso(true, &s.eso, dt)
        };
        let mut cf = mk(CbfForm::ClosedForm);
        let mut qp = mk(CbfForm::Qp);
        for k in 0..4000u64 {
            let t = k as f64 * dt;
            let q = axis.plant.measure();
            let (est, n) = count(|| eso.step(dt, q, u_prev));
            assert_eq!(n, 0, "eso allocated");
            let rp = r.at(t);
            let (u, n) = count(|| controller.step(&est, &rp, dt));
            if law == Law::Lmpc {
                lmpc_allocs += n;
            } else {
                assert_eq!(n, 0, "{law} allocated");
            }
            // The closed form never allocates, its clip projection included.
            let (o, n) = count(|| cf.filter(u, &est));
            assert_eq!(n, 0, "closed-form filter allocated");
            let (_, n) = count(|| qp.filter(u, &est));
            qp_allocs += n;
            let (_, n) = count(|| {
                let d = axis.noise.sample(k);
                axis.plant.step(o.u, d);
            });
            assert_eq!(n, 0, "plant/noise allocated");
            u_prev = o.u;
        }
        clips += cf.clip_projections;
        if law == Law::Tsmc {
            assert!(qp.qp_stats().0 > 50, "QP never solved: {:?}", qp.qp_stats());
        }
    }
    assert!(clips > 0, "the closed form's clip projection never ran");
    // Reported, not asserted: clarabel's own per-solve behaviour.
    println!("clarabel allocations: LMPC {lmpc_allocs} over 4000 cycles, CBF-QP {qp_allocs} over 16000 cycles");
}

#[test]
fn a_chain_cycle_does_not_allocate() {
    let toml = "start = { x = 0.0, y = 0.0 }\ngoal = { x = 4.0, y = 1.0 }\n[limits]\neta_max = 0.004\n[disturbance]\nsigma = 0.05\nmismatch = true\n";
    let s = Scenario::from_toml(toml, "alloc").unwrap();
    let p = Params::from_config(&s.model).unwrap();
    let r = LinearRestToRest::new(&p, (0.0, 0.0), (4.0, 1.0), 3.0);
    // LMPC's clarabel fallback is counted in the test above.
    for law in [Law::Tsmc, Law::Smc, Law::Lqr] {
        let mut chain = Chain::new(&s, law, Some(CbfForm::ClosedForm), 1, &r).unwrap();
        let mut modified = 0;
        for _ in 0..4000 {
            let (c, n) = count(|| chain.cycle(&r));
            assert_eq!(n, 0, "{law}: cycle {} allocated", c.k);
            modified += c.decision.veto.is_some() as u32;
        }
        // The filter acted, so its path was counted too.
        assert!(modified > 0, "{law}: the filter never acted");
    }
}
