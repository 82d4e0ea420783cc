//! What the plant measures about the loop: per-hop histograms, the
//! counters of what reached it, and the optional per-cycle record.

use std::collections::BTreeMap;
use std::path::Path;

use slosh_node::stats::{Latency, Summary};
use slosh_node::ProcError;
use slosh_wire::{Actuation, Chain};

/// Per-hop and per-stage histograms (ns).
pub struct Hops {
    pub e2e: Latency,
    plant_to_eso: Latency,
    eso_to_controller: Latency,
    controller_to_safety: Latency,
    safety_to_plant: Latency,
    eso: Latency,
    controller: Latency,
    safety: Latency,
    pub plant: Latency,
    pub wake_late: Latency,
    /// The bridge's measure: on a drive, the EtherCAT exchange's round trip.
    pub exchange: Latency,
}

impl Hops {
    pub fn new() -> Self {
        Self {
            e2e: Latency::new(),
            plant_to_eso: Latency::new(),
            eso_to_controller: Latency::new(),
            controller_to_safety: Latency::new(),
            safety_to_plant: Latency::new(),
            eso: Latency::new(),
            controller: Latency::new(),
            safety: Latency::new(),
            plant: Latency::new(),
            wake_late: Latency::new(),
            exchange: Latency::new(),
        }
    }

    #[inline]
    pub fn record(&mut self, c: &Chain, recv: u64) {
        self.e2e.record_span(c.m_pub, recv);
        self.plant_to_eso.record_span(c.m_pub, c.e_recv);
        self.eso.record_span(c.e_recv, c.e_pub);
        self.eso_to_controller.record_span(c.e_pub, c.c_recv);
        self.controller.record_span(c.c_recv, c.c_pub);
        self.controller_to_safety.record_span(c.c_pub, c.a_recv);
        self.safety.record_span(c.a_recv, c.a_pub);
        self.safety_to_plant.record_span(c.a_pub, recv);
    }

    pub fn all(&self) -> [(&'static str, &Latency); 11] {
        [
            ("e2e", &self.e2e),
            ("hop_plant_to_eso", &self.plant_to_eso),
            ("hop_eso_to_controller", &self.eso_to_controller),
            ("hop_controller_to_safety", &self.controller_to_safety),
            ("hop_safety_to_plant", &self.safety_to_plant),
            ("compute_eso", &self.eso),
            ("compute_controller", &self.controller),
            ("compute_safety", &self.safety),
            ("compute_plant", &self.plant),
            ("plant_wake_late", &self.wake_late),
            ("bridge_exchange", &self.exchange),
        ]
    }
}

/// One recorded cycle (only with --record).
#[derive(Clone, Copy, serde::Serialize)]
pub struct Row {
    pub t: f64,
    pub x: [f64; 8],
    pub u: [f64; 2],
    pub flags: u32,
}

impl Hops {
    /// Every histogram's summary by name; each also goes to `<out>/<name>.hgrm`.
    pub fn summaries(&self, out: &Path) -> Result<BTreeMap<String, Summary>, ProcError> {
        let mut hist = BTreeMap::new();
        for (name, h) in self.all() {
            hist.insert(name.to_string(), h.summary());
            h.write_hgrm(&out.join(format!("{name}.hgrm")))
                .map_err(|e| ProcError::Failed(format!("{name}.hgrm: {e}")))?;
        }
        Ok(hist)
    }
}

/// What reached the plant and what it did about it.
#[derive(Default)]
pub struct Counts {
    /// Periods whose Actuation came too late.
    pub misses: u64,
    /// Actuations for a period already over.
    pub late_actuations: u64,
    /// Misses in a row (the safety filter is silent).
    pub consecutive: u64,
    /// Cycles braked by the safe stop.
    pub safe_stops: u64,
    /// Largest |u| applied.
    pub max_abs_u: f64,
    /// Actuations with a non-finite input.
    pub non_finite_received: u64,
    /// Actuations beyond the servo's bound.
    pub beyond_bound_received: u64,
}

impl Counts {
    /// The plant's own record of an Actuation that reached it in time.
    pub fn received(&mut self, a: &Actuation, u_hard: f64) {
        self.consecutive = 0;
        if !(a.u[0].is_finite() && a.u[1].is_finite()) {
            self.non_finite_received += 1;
        } else if a.u[0].abs().max(a.u[1].abs()) > u_hard {
            self.beyond_bound_received += 1;
        }
    }
}
