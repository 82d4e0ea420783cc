//! The CPU budget: a swap's new law must fit the period at all, and the
//! active controller runs on the chain's core only while the chain's
//! compute fits [`CHAIN_BUDGET`] of it.

use slosh_wire::ProcessKind;

use super::{Action, Role, Supervisor, CHAIN_BUDGET, LAW_BUDGET};

impl Supervisor {
    /// Controller `id` is prepared: a swap's shadow starts if its dry-run
    /// compute fits the period.
    pub(super) fn controller_ready(&mut self, id: u32, dry_ns: u64, out: &mut Vec<Action>) {
        if !self
            .swap
            .as_ref()
            .is_some_and(|s| s.id == id && !s.shadowing)
        {
            return;
        }
        let period = self.policy.period_ns;
        let limit = (LAW_BUDGET * period as f64) as u64;
        if dry_ns > limit {
            let cycle = self.last_cycle;
            out.push(Action::Alarm {
                cycle,
                text: format!(
                    "controller {id}: dry-run compute p99 {:.0} µs exceeds {:.0} µs of the {:.0} µs period: swap refused",
                    us(dry_ns),
                    us(limit),
                    us(period)
                ),
            });
            out.push(Action::AnnounceRefusal { id });
            self.refused(id, cycle, out);
            return;
        }
        if let Some(s) = &mut self.swap {
            s.shadowing = true;
        }
        out.push(Action::Shadow { id });
    }

    /// Where the newly active controller `id` runs: on the chain's core if
    /// its compute fits the budget beside the other stages, else beside.
    pub(super) fn promote(&self, id: u32) -> Action {
        let of = |kind, id| self.compute.get(&(kind, id)).copied().unwrap_or(0);
        let own = of(ProcessKind::Controller, id);
        let others: u64 = [ProcessKind::Plant, ProcessKind::Eso, ProcessKind::Safety]
            .into_iter()
            .map(|k| of(k, 0))
            .sum();
        let budget = (CHAIN_BUDGET * self.policy.period_ns as f64) as u64;
        let (role, verdict) = if others + own <= budget {
            (Role::Chain, "on the chain's core")
        } else {
            (Role::Beside, "stays on the other core")
        };
        let cmp = if role == Role::Chain {
            "within the budget"
        } else {
            "> budget"
        };
        Action::Place {
            kind: ProcessKind::Controller,
            id,
            at: "promote",
            role,
            why: format!(
                "active: {verdict} (chain compute p99 {:.0} + {:.0} µs {cmp} {:.0} µs)",
                us(others),
                us(own),
                us(budget)
            ),
        }
    }
}

fn us(ns: u64) -> f64 {
    ns as f64 * 1e-3
}
