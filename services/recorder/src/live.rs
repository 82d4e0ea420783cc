//! The live view: the recorder's samples, decimated, on a Foxglove
//! WebSocket server (the foxglove crate), so a user opens Foxglove on the
//! rig's network and watches the container path, η̄ against its limit, the
//! input, the tracking error, vetoes and the chain's latency.
//!
//! It runs in the recorder process, off the chain's core; the server runs
//! on the crate's own threads and logging never blocks (a slow client
//! loses messages, the recorder does not wait). Nothing is formatted for a
//! channel nobody subscribed to.

use std::sync::Arc;

use foxglove::{Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use serde_json::{json, Value};
use slosh_model::{Params, Reference};
use slosh_record::PlanRecord;
use slosh_reference::{Schedule, Trajectory};
use slosh_wire::actuation_flags::{MODIFIED, VETO};
use slosh_wire::{Actuation, Measurement};

/// How long the end of a run waits for the live view's clients.
pub const STOP_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Every how many cycles a sample is published (1 kHz → 50 Hz).
pub const DECIMATE: u64 = 20;

/// The channels: topic, schema name, field names (all numbers).
const CHANNELS: [(&str, &str, &[&str]); 5] = [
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

fn schema_of(fields: &[&str]) -> String {
    let props: serde_json::Map<String, Value> = fields
        .iter()
        .map(|f| (f.to_string(), json!({"type": "number"})))
        .collect();
    json!({"type": "object", "properties": props, "required": fields}).to_string()
}

/// The server and its channels.
pub struct Live {
    _ctx: Arc<Context>,
    server: WebSocketServerHandle,
    channels: Vec<Arc<RawChannel>>,
    params: Params,
    eta_max: f64,
    u_max: f64,
    plans: Option<Schedule<Box<Trajectory>>>,
    /// The newest measurement of a published cycle, waiting for its actuation.
    pending: Option<Measurement>,
    /// Messages published (all channels).
    pub published: u64,
}

impl Live {
    /// Serve on `addr` (host:port; port 0 picks one).
    pub fn start(addr: &str, scenario: &slosh_scenario::Scenario) -> Result<Self, String> {
        let (host, port) = addr
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h, p.parse::<u16>().ok()?)))
            .ok_or_else(|| format!("--live {addr}: not HOST:PORT"))?;
        let params = Params::from_config(&scenario.model).map_err(|e| format!("model: {e}"))?;
        let ctx = Context::new();
        let mut channels = Vec::new();
        for (topic, name, fields) in CHANNELS {
            let ch = ctx
                .channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(
                    name,
                    "jsonschema",
                    schema_of(fields).into_bytes(),
                ))
                .build_raw()
                .map_err(|e| format!("live channel {topic}: {e}"))?;
            channels.push(ch);
        }
        let server = WebSocketServer::new()
            .name("slosh")
            .bind(host, port)
            .context(&ctx)
            .start_blocking()
            .map_err(|e| format!("--live {addr}: {e}"))?;
        Ok(Self {
            _ctx: ctx,
            server,
            channels,
            params,
            eta_max: scenario.limits.eta_max,
            u_max: scenario.limits.u_max[0].max(scenario.limits.u_max[1]),
            plans: None,
            pending: None,
            published: 0,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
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

    /// A measurement: kept if its cycle is one to publish.
    pub fn on_measurement(&mut self, m: &Measurement) {
        if m.seq.is_multiple_of(DECIMATE) {
            self.pending = Some(*m);
        }
    }

    /// An actuation: with the measurement of its cycle, one message per channel.
    pub fn on_actuation(&mut self, a: &Actuation) {
        let Some(m) = self.pending.filter(|m| m.seq == a.seq) else {
            return;
        };
        self.pending = None;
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
        let msgs = [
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
        ];
        for (ch, msg) in self.channels.iter().zip(msgs) {
            if ch.has_sinks() {
                ch.log(msg.to_string().as_bytes());
                self.published += 1;
            }
        }
    }

    /// Close the connections and stop the server, waiting at most
    /// [`STOP_GRACE`] for the clients' sends: a client that never reads
    /// keeps its send task waiting on a full socket for good, and the
    /// launcher kills a recorder that does not exit (before, such a client
    /// failed the run). Returns the clients cut off (connected and not done
    /// within the grace; the process exits with their tasks).
    pub fn stop(self) -> u64 {
        let connected = self.server.client_count() as u64;
        let shutdown = self.server.stop();
        let (done_tx, done_rx) = std::sync::mpsc::channel();
        let waiter = std::thread::Builder::new()
            .name("live-stop".into())
            .spawn(move || {
                shutdown.wait_blocking();
                let _ = done_tx.send(());
            });
        match waiter {
            Ok(_) if done_rx.recv_timeout(STOP_GRACE).is_ok() => 0,
            _ => {
                eprintln!(
                    "slosh-recorder: live view: {connected} client(s) still owed data at the end, cut off"
                );
                connected
            }
        }
    }
}
