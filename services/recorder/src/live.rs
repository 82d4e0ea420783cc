//! The live view: the recorder's samples, decimated, on a Foxglove
//! WebSocket server (the foxglove crate), so a user opens Foxglove on the
//! rig's network and watches the container path, η̄ against its limit, the
//! input, the tracking error, vetoes and the chain's latency.
//!
//! It runs in the recorder process, off the chain's core; the server runs
//! on the crate's own threads and logging never blocks (a slow client
//! loses messages, the recorder does not wait). Nothing is serialised for
//! a channel nobody subscribed to. The topics and their messages are
//! `slosh_record::view`'s, the same in a log's MCAP export.

use std::sync::Arc;

use foxglove::{Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use slosh_record::view::{schema, View, TOPICS};
use slosh_record::PlanRecord;
use slosh_wire::{Actuation, Measurement};

/// How long the end of a run waits for the live view's clients.
pub const STOP_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Every how many cycles a sample is published (1 kHz → 50 Hz).
pub const DECIMATE: u64 = 20;

/// The server and its channels.
pub struct Live {
    _ctx: Arc<Context>,
    server: WebSocketServerHandle,
    channels: Vec<Arc<RawChannel>>,
    view: View,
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
        let view = View::new(scenario)?;
        let ctx = Context::new();
        let mut channels = Vec::new();
        for (topic, name, fields) in TOPICS {
            let ch = ctx
                .channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema(fields).into_bytes()))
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
            view,
            published: 0,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// A plan (the first one or a replan): the reference of the errors.
    pub fn on_plan(&mut self, p: &PlanRecord) {
        self.view.on_plan(p);
    }

    /// A measurement: kept if its cycle is one to publish.
    pub fn on_measurement(&mut self, m: &Measurement) {
        if m.seq.is_multiple_of(DECIMATE) {
            self.view.on_measurement(m);
        }
    }

    /// An actuation: with the measurement of its cycle, one message per
    /// channel (the server stamps it with the wall clock, as the MCAP
    /// export stamps a log's).
    pub fn on_actuation(&mut self, a: &Actuation) {
        let Some(msgs) = self.view.on_actuation(a) else {
            return;
        };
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
