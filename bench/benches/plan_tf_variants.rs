//! How the table41 minimum time depends on the formulation: N, the rest
//! input at both ends (zero snap on the first/last segment), and limits
//! enforced between nodes or only at them. The thesis reports 6.0901 s
//! (CasADi/IPOPT, N = 200) for (2.64).
//!
//! `cargo bench -p slosh-bench --bench plan_tf_variants`

use std::time::Instant;

use slosh_bench::scenario_path;
use slosh_model::Params;
use slosh_plan::timeopt::{self, ToOptions, ToProblem};
use slosh_plan::FlatModel;
use slosh_scenario::Scenario;

fn main() {
    let base = Scenario::load(scenario_path("table41.toml")).expect("scenario loads");
    let params = Params::from_config(&base.model).expect("valid model");
    let model = FlatModel::from_params(&params);
    println!(
        "{:>5} {:>11} {:>14} {:>12} {:>12} {:>9}",
        "N", "rest input", "between nodes", "T* (s)", "bracket (s)", "ms"
    );
    for n in [100usize, 200, 400, 800] {
        for rest_input in [true, false] {
            for between_nodes in [true, false] {
                let mut s = base.clone();
                s.planner.segments = n;
                let opts = ToOptions {
                    rest_input,
                    between_nodes,
                    ..ToOptions::default()
                };
                let prob = ToProblem::from_scenario(&s, &model, opts).expect("valid problem");
                let t0 = Instant::now();
                let sol = timeopt::min_time(&prob).expect("solves");
                println!(
                    "{:>5} {:>11} {:>14} {:>12.6} {:>12.2e} {:>9.0}",
                    n,
                    rest_input,
                    between_nodes,
                    sol.t_f,
                    sol.t_f - sol.t_lower,
                    t0.elapsed().as_secs_f64() * 1e3
                );
            }
        }
    }
}
