//! The filter's ports in shared memory: what [`crate::decide::Io`] is in
//! the process.

use slosh_model::{RefPoint, Reference};
use slosh_node::clock::now_ns;
use slosh_node::plans::PlanFeed;
use slosh_node::ProcError;
use slosh_wire::*;

use crate::decide::Io;

pub struct Shm<'a> {
    pub member: &'a Member,
    pub est_sub: Sub<Estimate>,
    pub act_pub: Pub<Actuation>,
    /// The plans; the reference of cycle k is theirs at t_k.
    pub plans: PlanFeed,
}

impl Io for Shm<'_> {
    fn latest_estimate(&mut self) -> Option<Estimate> {
        self.est_sub.latest()
    }

    fn reference(&mut self, t: f64) -> RefPoint {
        self.plans.poll(t);
        self.plans.schedule().at(t)
    }

    fn send(&mut self, a: Actuation) -> Result<(), ProcError> {
        self.act_pub
            .send(a)
            .map_err(|e| ProcError::Failed(format!("actuation {}: {e}", a.seq)))
    }

    fn report(&mut self, s: Status) {
        self.member.report(s)
    }

    fn now(&self) -> u64 {
        now_ns()
    }
}
