//! The lifecycle's order: an implementation is prepared, enabled, cycled
//! and disabled in that order only, and disabled on every way out.

use std::sync::{Arc, Mutex};

use slosh_bridge::*;
use slosh_model::{Input, State, Q4};

/// Records what the bridge was asked to do.
struct Probe {
    calls: Arc<Mutex<Vec<String>>>,
    refuse_prepare: bool,
    fault: Option<Fault>,
}

impl Probe {
    fn log(&self, s: &str) {
        self.calls.lock().unwrap().push(s.into());
    }
}

impl ServoBridge for Probe {
    fn kind(&self) -> BridgeKind {
        BridgeKind::Sim
    }
    fn liquid(&self) -> LiquidSource {
        LiquidSource::Simulated
    }
    fn prepare(&mut self) -> Result<(), BridgeError> {
        self.log("prepare");
        if self.refuse_prepare {
            return Err(BridgeError::Device(
                "vendor 0x1 product 0x2, not 0x83/0x7".into(),
            ));
        }
        Ok(())
    }
    fn enable(&mut self) -> Result<(), BridgeError> {
        self.log("enable");
        Ok(())
    }
    fn measure(&mut self, _late: Option<std::time::Duration>) -> Q4 {
        self.log("measure");
        Q4::zeros()
    }
    fn apply(&mut self, k: u64, _u: Input) {
        self.log(&format!("apply {k}"));
    }
    fn state(&self) -> State {
        State::zeros()
    }
    fn container_velocity(&self) -> [f64; 2] {
        [0.0; 2]
    }
    fn fault(&self) -> Option<Fault> {
        self.fault
    }
    fn disable(&mut self) {
        self.log("disable");
    }
}

fn probe(refuse_prepare: bool) -> (Bridge, Arc<Mutex<Vec<String>>>) {
    let calls = Arc::new(Mutex::new(Vec::new()));
    let b = Bridge::new(Box::new(Probe {
        calls: calls.clone(),
        refuse_prepare,
        fault: None,
    }));
    (b, calls)
}

#[test]
fn a_run_goes_prepare_enable_cycles_disable() {
    let (mut b, calls) = probe(false);
    assert_eq!(b.status().phase, Phase::Created);
    b.prepare().unwrap();
    assert_eq!(b.status().phase, Phase::Prepared);
    b.enable().unwrap();
    for k in 0..2 {
        b.measure(None);
        b.apply(k, Input::zeros());
    }
    b.disable();
    b.disable();
    assert_eq!(b.status().phase, Phase::Disabled);
    // Disabled once; an input after that moves nothing.
    b.apply(2, Input::new(1.0, 0.0));
    drop(b);
    assert_eq!(
        *calls.lock().unwrap(),
        ["prepare", "enable", "measure", "apply 0", "measure", "apply 1", "disable"]
    );
}

#[test]
fn out_of_order_steps_are_refused_and_inputs_ignored_until_enabled() {
    let (mut b, calls) = probe(false);
    let e = b.enable().unwrap_err().to_string();
    assert!(e.contains("enable when Created"), "{e}");
    b.apply(0, Input::new(1.0, 0.0));
    b.prepare().unwrap();
    assert!(b.prepare().is_err(), "prepared twice");
    assert_eq!(*calls.lock().unwrap(), ["prepare", "prepare"]);
}

#[test]
fn a_bridge_dropped_on_an_error_path_is_disabled() {
    let (mut b, calls) = probe(false);
    b.prepare().unwrap();
    b.enable().unwrap();
    drop(b);
    assert_eq!(calls.lock().unwrap().last().unwrap(), "disable");

    // Refused at prepare: never enabled, so nothing to disable.
    let (mut b, calls) = probe(true);
    let e = b.prepare().unwrap_err();
    assert!(matches!(e, BridgeError::Device(_)), "{e}");
    assert_eq!(b.status().phase, Phase::Created);
    drop(b);
    assert_eq!(*calls.lock().unwrap(), ["prepare"]);
}

#[test]
fn the_status_carries_the_latched_fault_and_the_kind() {
    let fault = Fault {
        kind: FaultKind::Drive,
        code: 0x7500,
        cycle: 1234,
    };
    let b = Bridge::new(Box::new(Probe {
        calls: Default::default(),
        refuse_prepare: false,
        fault: Some(fault),
    }));
    let s = b.status();
    assert_eq!(s.fault, Some(fault));
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"kind\":\"sim\""), "{json}");
}

#[test]
fn profile_names_parse_with_reasons() {
    assert_eq!("sim".parse::<BridgeKind>(), Ok(BridgeKind::Sim));
    assert_eq!("ethercat".parse::<BridgeKind>(), Ok(BridgeKind::Ethercat));
    let e = "can".parse::<BridgeKind>().unwrap_err();
    assert!(e.contains("\"can\": not a bridge (sim, ethercat)"), "{e}");
}
