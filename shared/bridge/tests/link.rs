//! A drive behind a link that is down: the bridge says so by name, after
//! its start-up limit, instead of "no EtherCAT device answered".

use std::sync::Arc;
use std::time::{Duration, Instant};

use slosh_bridge::ethercat::{EthercatBridge, EthercatConfig, Link, Setup};
use slosh_bridge::Bridge;
use slosh_model::Params;

mod common;
use common::{ip, Veth};

#[test]
fn a_link_without_carrier_is_named_in_the_error() {
    let veth = Veth::new("sll");
    let host = veth.host.clone();
    // Only this end up: no carrier (the far end, the "cable", is down).
    ip(&["link", "set", &host, "up"]);
    let cfg: EthercatConfig = toml::from_str(&format!(
        "interface = \"{host}\"\npulses_per_rev = 1048576\ntravel_per_rev = 0.1\nsoft_limits = [-1.0, 1.0]\nstep_timeout_ms = 20\n"
    ))
    .unwrap();
    let setup = Setup {
        params: Params::from_config(&Default::default()).unwrap(),
        start: [0.0, 0.0],
        dt: 1e-3,
        substeps: 4,
        u_bound: 10.0,
        moves_y: false,
    };
    let link = Link::Interface {
        on_thread: Arc::new(|| Ok(())),
    };
    let mut b = Bridge::new(Box::new(EthercatBridge::new(cfg, setup, link)));
    let t0 = Instant::now();
    let err = b
        .prepare()
        .expect_err("a link without carrier was used")
        .to_string();
    assert!(
        err.contains(&host) && err.contains("link is lowerlayerdown") && err.contains("cable"),
        "{err}"
    );
    // The start-up limit is 10 steps of 20 ms.
    let waited = t0.elapsed();
    assert!(
        waited >= Duration::from_millis(200) && waited < Duration::from_secs(5),
        "gave up after {waited:?}"
    );
}
