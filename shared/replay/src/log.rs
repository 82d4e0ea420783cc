//! A flight-recorder log read into what the replay needs: the run's
//! scenario and settings, and its samples by topic in cycle order.

use std::collections::BTreeMap;
use std::path::Path;

use slosh_control::cbf::parse_filter;
use slosh_control::{CbfForm, Law};
use slosh_record::{End, Header, PlanRecord, Reader, Record, Sample};
use slosh_reference::{Schedule, Trajectory};
use slosh_scenario::Scenario;
use slosh_wire::{Actuation, Command, Estimate, Measurement};

use crate::ReplayError;

/// A log, read.
pub struct Log {
    /// Its header.
    pub header: Header,
    /// The scenario the run used (the header's text).
    pub scenario: Scenario,
    /// The run's law.
    pub law: Law,
    /// The run's CBF form.
    pub cbf: Option<CbfForm>,
    /// realtime (the gate judges commands by age) or lockstep/sim.
    pub realtime: bool,
    /// Where reading stopped.
    pub end: End,
    /// How many records were read.
    pub records: u64,
    /// Every Measurement, by cycle.
    pub measurements: BTreeMap<u64, Measurement>,
    /// Every Estimate, by cycle.
    pub estimates: BTreeMap<u64, Estimate>,
    /// Every Command (all controllers), in the order recorded.
    pub commands: Vec<Command>,
    /// Every Actuation, by cycle.
    pub actuations: BTreeMap<u64, Actuation>,
    /// The plans, first one first.
    pub plans: Vec<PlanRecord>,
    /// Everything else (status, control, replans), kept for a replay log.
    pub rest: Vec<Record>,
}

impl Log {
    /// Read `path`; the header's scenario and settings must parse.
    pub fn read(path: &Path) -> Result<Self, ReplayError> {
        let mut reader = Reader::open(path).map_err(|e| ReplayError::Input(e.to_string()))?;
        let header = reader.header().clone();
        let field = |name: &str, why: String| {
            ReplayError::Input(format!("{}: header {name}: {why}", path.display()))
        };
        let scenario = Scenario::from_toml(&header.scenario_text, &header.scenario_path)
            .map_err(|e| field("scenario_text", e.to_string()))?;
        let law: Law = header
            .controller
            .parse()
            .map_err(|e: String| field("controller", e))?;
        let cbf = parse_filter(&header.cbf).map_err(|e| field("cbf", e))?;
        let mut log = Self {
            realtime: header.mode == "realtime",
            header,
            scenario,
            law,
            cbf,
            end: End::Complete,
            records: 0,
            measurements: BTreeMap::new(),
            estimates: BTreeMap::new(),
            commands: Vec::new(),
            actuations: BTreeMap::new(),
            plans: Vec::new(),
            rest: Vec::new(),
        };
        for r in reader.by_ref() {
            match r.sample {
                Sample::Measurement(m) => {
                    log.measurements.insert(m.seq, m);
                }
                Sample::Estimate(e) => {
                    log.estimates.insert(e.seq, e);
                }
                Sample::Command(c) => log.commands.push(c),
                Sample::Actuation(a) => {
                    log.actuations.insert(a.seq, a);
                }
                Sample::Plan(p) => log.plans.push(p),
                sample => log.rest.push(Record {
                    recv_ns: r.recv_ns,
                    sample,
                }),
            }
        }
        log.records = reader.records();
        log.end = reader.end().cloned().unwrap_or(End::Complete);
        log.plans.sort_by_key(|p| p.seq);
        Ok(log)
    }

    /// The plans as the stages followed them.
    pub fn schedule(&self, path: &Path) -> Result<Schedule<Box<Trajectory>>, ReplayError> {
        let bad =
            |why: &str| ReplayError::Input(format!("{}: plan records: {why}", path.display()));
        let mut plans = self.plans.iter().map(|p| {
            p.trajectory()
                .filter(|t| t.validate().is_ok())
                .ok_or_else(|| bad(&format!("epoch {} is not a valid trajectory", p.seq)))
        });
        let first = plans.next().ok_or_else(|| bad("none in the log"))??;
        let mut schedule = Schedule::new(first);
        for p in plans {
            schedule
                .offer(p?, 0.0)
                .map_err(|(_, e)| bad(&e.to_string()))?;
        }
        Ok(schedule)
    }

    /// A run with swaps has several laws: `--controller` of the first one
    /// still replaces them all.
    pub fn has_swaps(&self) -> bool {
        let first = self.commands.first().map(|f| f.controller_id);
        self.commands.iter().any(|c| Some(c.controller_id) != first)
    }
}
