//! The view: what a user watches of a run, the same live (the recorder's
//! Foxglove server) and in a log's MCAP export, so that one Foxglove layout
//! (deploy/foxglove/slosh-layout.json) opens both. One message per topic and
//! cycle: the container against its reference, the sloshing against its
//! limit, the input, the safety filter and the chain's latency.

use std::collections::BTreeMap;

use serde_json::{json, Value};
use slosh_model::{Params, Reference};
use slosh_reference::{Schedule, Trajectory};
use slosh_scenario::Scenario;
use slosh_wire::actuation_flags::{MODIFIED, VETO};
use slosh_wire::{Actuation, Measurement};

use crate::PlanRecord;

/// The topics: name, schema name, fields (all numbers). `t` is the plan
/// time (s); lengths m, inputs m/s², latencies µs.
pub const TOPICS: [(&str, &str, &[&str]); 5] = [
    (
        "/container",
        "slosh.Container",
        &["t", "x0", "y0", "x_ref", "y_ref", "error_x", "error_y"],
    ),
    (
        "/sloshing",
        "slosh.Sloshing",
        &["t", "x1", "y1", "eta_bar", "eta_max"],
    ),
    (
        "/input",
        "slosh.Input",
        &["t", "ux", "uy", "ux_nominal", "uy_nominal", "u_max"],
    ),
    (
        "/safety",
        "slosh.Safety",
        &["t", "h", "modified", "vetoed", "active_controller", "flags"],
    ),
    (
        "/latency",
        "slosh.Latency",
        &["t", "chain_us", "plant_to_estimate_us"],
    ),
];

/// The JSON Schema of a topic's messages.
pub fn schema(fields: &[&str]) -> String {
    let props: serde_json::Map<String, Value> = fields
        .iter()
        .map(|f| (f.to_string(), json!({"type": ["number", "null"]})))
        .collect();
    json!({"type": "object", "properties": props, "required": fields}).to_string()
}

/// Pairs each cycle's measurement with its actuation and the plan in force.
pub struct View {
    params: Params,
    eta_max: f64,
    u_max: f64,
    plans: Option<Schedule<Box<Trajectory>>>,
    /// Measurements waiting for their cycle's actuation, by cycle (a
    /// recorder drains one topic after another, so several can wait).
    pending: BTreeMap<u64, Measurement>,
}

impl View {
    /// The view of a run of `scenario`.
    pub fn new(scenario: &Scenario) -> Result<Self, String> {
        let params = Params::from_config(&scenario.model).map_err(|e| format!("model: {e}"))?;
        Ok(Self {
            params,
            eta_max: scenario.limits.eta_max,
            u_max: scenario.limits.u_max[0].max(scenario.limits.u_max[1]),
            plans: None,
            pending: BTreeMap::new(),
        })
    }

    /// A plan (the first one or a replan): the reference of the errors.
    pub fn on_plan(&mut self, p: &PlanRecord) {
        let Some(tr) = p.trajectory().filter(|t| t.validate().is_ok()) else {
            return;
        };
        match &mut self.plans {
            None => self.plans = Some(Schedule::new(tr)),
            Some(s) => {
                let _ = s.offer(tr, 0.0);
            }
        }
    }

    /// A measurement, kept for the actuation of its cycle.
    pub fn on_measurement(&mut self, m: &Measurement) {
        self.pending.insert(m.seq, *m);
    }

    /// An actuation: with its cycle's measurement, one message per topic of
    /// [`TOPICS`], in that order (None without it). Measurements of earlier
    /// cycles are dropped: their actuations are not coming.
    pub fn on_actuation(&mut self, a: &Actuation) -> Option<[Value; 5]> {
        let m = self.pending.remove(&a.seq);
        self.pending.retain(|&k, _| k > a.seq);
        let m = m?;
        let t = m.t;
        let [x1, y1, x0, y0] = m.q;
        let (xr, yr) = match &self.plans {
            Some(p) => {
                let r = p.at(t);
                (r.q[2], r.q[3])
            }
            None => (f64::NAN, f64::NAN),
        };
        let eta = slosh_model::height::eta_bar(&self.params, x1, y1);
        let us = |a: u64, b: u64| b.saturating_sub(a) as f64 * 1e-3;
        Some([
            json!({"t": t, "x0": x0, "y0": y0, "x_ref": xr, "y_ref": yr,
                   "error_x": x0 - xr, "error_y": y0 - yr}),
            json!({"t": t, "x1": x1, "y1": y1, "eta_bar": eta, "eta_max": self.eta_max}),
            json!({"t": t, "ux": a.u[0], "uy": a.u[1], "ux_nominal": a.u_nominal[0],
                   "uy_nominal": a.u_nominal[1], "u_max": self.u_max}),
            json!({"t": t, "h": a.h, "modified": (a.flags & MODIFIED != 0) as u8,
                   "vetoed": (a.flags & VETO != 0) as u8,
                   "active_controller": a.active_controller, "flags": a.flags}),
            json!({"t": t, "chain_us": us(a.chain.m_pub, a.chain.a_pub),
                   "plant_to_estimate_us": us(a.chain.m_pub, a.chain.e_pub)}),
        ])
    }
}
