//! Where each process goes: `--affinity NAME=CPU,...`, the chain's core
//! and the one beside it.

use std::collections::BTreeMap;

use slosh_node::clock::cpus;
use slosh_wire::ProcessKind;

use crate::supervisor::Role;
use crate::LaunchError;

/// The placement measured best on the 2-core machine (docs/results.md, "Loop latency"):
/// the whole chain and the canary on CPU 1 (a wake-up on the same core
/// costs a few µs, across cores tens), planner and launcher on CPU 0.
pub const DEFAULT_AFFINITY: &str =
    "plant=1,eso=1,controller=1,safety=1,canary=1,planner=0,launcher=0";

/// Where each process goes.
#[derive(Debug, Clone, Default)]
pub struct Placement {
    /// CPU per process name.
    pub cpu: BTreeMap<String, usize>,
}

const PLACEABLE: [&str; 7] = [
    "plant",
    "eso",
    "controller",
    "safety",
    "planner",
    "canary",
    "launcher",
];

/// Parse `--affinity` (`none` or empty: the kernel places everything).
pub fn parse_affinity(s: &str) -> Result<Placement, LaunchError> {
    let mut p = Placement::default();
    let n = cpus();
    // The default needs two CPUs; on one, leave placement to the kernel.
    if s.trim().is_empty() || s == "none" || (s == DEFAULT_AFFINITY && n < 2) {
        return Ok(p);
    }
    for item in s.split(',') {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| LaunchError::Input(format!("--affinity: '{item}' is not NAME=CPU")))?;
        let k = k.trim();
        if !PLACEABLE.contains(&k) {
            return Err(LaunchError::Input(format!(
                "--affinity: unknown process '{k}', expected one of {}",
                PLACEABLE.join(", ")
            )));
        }
        let cpu: usize = v.trim().parse().map_err(|_| {
            LaunchError::Input(format!("--affinity: CPU '{v}' of {k} is not a number"))
        })?;
        if cpu >= n {
            return Err(LaunchError::Input(format!(
                "--affinity: CPU {cpu} of {k} does not exist (this machine has {n})"
            )));
        }
        p.cpu.insert(k.to_string(), cpu);
    }
    Ok(p)
}

impl Placement {
    /// The CPU that carries the chain (the plant's), if placed.
    pub fn chain_cpu(&self) -> Option<usize> {
        self.cpu.get("plant").copied()
    }

    /// The canary's CPU: where placed, else the chain's.
    pub fn canary_cpu(&self) -> Option<usize> {
        self.cpu.get("canary").copied().or(self.chain_cpu())
    }

    /// The CPU that does not carry the chain: where processes are prepared
    /// (the launcher's, else the planner's, else any other than the chain's).
    pub fn off_chain_cpu(&self) -> Option<usize> {
        let chain = self.chain_cpu()?;
        self.cpu
            .get("launcher")
            .or_else(|| self.cpu.get("planner"))
            .copied()
            .filter(|c| *c != chain)
            .or_else(|| (0..cpus()).find(|c| *c != chain))
    }

    /// The CPU of process `kind` (None: left to the kernel).
    pub fn cpu_of(&self, kind: ProcessKind) -> Option<usize> {
        self.cpu.get(kind.name()).copied()
    }

    /// CPU and SCHED_FIFO priority of `role` for process `kind`.
    pub fn of_role(
        &self,
        role: Role,
        kind: ProcessKind,
        fifo: Option<i32>,
    ) -> (Option<usize>, Option<i32>) {
        match role {
            Role::Chain => (self.cpu_of(kind), fifo),
            Role::Beside => (self.off_chain_cpu(), fifo),
            Role::Off => (self.off_chain_cpu(), None),
        }
    }

    /// Keep this run's chain off a core where another running run's chain
    /// runs at real-time priority (two chains on one core both miss
    /// deadlines). `others`: (run, chain CPU, SCHED_FIFO) of the runs
    /// running now. With `movable` (the default placement) the chain moves
    /// to the other core and what ran there moves to the chain's; else the
    /// placement stays. What was found and done, for a warning.
    pub fn beside_other_runs(
        &mut self,
        fifo: Option<i32>,
        movable: bool,
        others: &[(String, Option<usize>, Option<i32>)],
    ) -> Option<String> {
        fifo?;
        let chain = self.chain_cpu()?;
        let crowding = |cpu: usize| -> Vec<&str> {
            others
                .iter()
                .filter(|o| o.1 == Some(cpu) && o.2.is_some())
                .map(|o| o.0.as_str())
                .collect()
        };
        let here = crowding(chain);
        if here.is_empty() {
            return None;
        }
        let found = format!(
            "run {} runs its chain on CPU {chain} at SCHED_FIFO too",
            here.join(", ")
        );
        let other = self.off_chain_cpu().filter(|o| crowding(*o).is_empty());
        match other {
            Some(o) if movable => {
                for cpu in self.cpu.values_mut() {
                    *cpu = if *cpu == chain {
                        o
                    } else if *cpu == o {
                        chain
                    } else {
                        *cpu
                    };
                }
                Some(format!("{found}: this run's chain goes to CPU {o}"))
            }
            _ => Some(format!(
                "{found}: both will miss deadlines (stop one, or give this one an --affinity on a free core)"
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn default() -> Placement {
        let mut p = Placement::default();
        for (k, c) in [
            ("plant", 1),
            ("eso", 1),
            ("controller", 1),
            ("safety", 1),
            ("canary", 1),
            ("planner", 0),
            ("launcher", 0),
        ] {
            p.cpu.insert(k.into(), c);
        }
        p
    }

    #[test]
    fn a_second_run_moves_its_chain_off_the_first_ones_core() {
        let first = [("a".to_string(), Some(1), Some(50))];
        let mut p = default();
        let said = p.beside_other_runs(Some(50), true, &first).unwrap();
        assert!(
            said.contains("run a runs its chain on CPU 1") && said.ends_with("goes to CPU 0"),
            "{said}"
        );
        assert_eq!(p.chain_cpu(), Some(0));
        assert_eq!(p.cpu_of(ProcessKind::Safety), Some(0));
        assert_eq!(p.cpu_of(ProcessKind::Planner), Some(1));
        assert_eq!(p.cpu["canary"], 0);
        // An explicit placement is kept, with the warning.
        let mut p = default();
        let said = p.beside_other_runs(Some(50), false, &first).unwrap();
        assert!(said.contains("both will miss deadlines"), "{said}");
        assert_eq!(p.chain_cpu(), Some(1));
        // Both cores taken: nowhere to go.
        let both = [first[0].clone(), ("b".to_string(), Some(0), Some(50))];
        let mut p = default();
        assert!(p
            .beside_other_runs(Some(50), true, &both)
            .unwrap()
            .contains("both will miss"));
        assert_eq!(p.chain_cpu(), Some(1));
    }

    #[test]
    fn runs_that_do_not_compete_are_left_alone() {
        let mut p = default();
        // Another run at normal priority, or on the other core, or this
        // one without SCHED_FIFO.
        for others in [
            vec![("a".to_string(), Some(1), None)],
            vec![("a".to_string(), Some(0), Some(50))],
            vec![("a".to_string(), None, None)],
        ] {
            assert_eq!(p.beside_other_runs(Some(50), true, &others), None);
        }
        assert_eq!(
            p.beside_other_runs(None, true, &[("a".into(), Some(1), Some(50))]),
            None
        );
        assert_eq!(p.chain_cpu(), Some(1));
    }
}
