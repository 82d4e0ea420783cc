//! slosh-plot: the thesis' Chapter 4 figures and latency percentile plots,
//! each written as PNG and SVG (the same figure), from recorded runs.
//!
//! * [`Series`]: one run as columns per control cycle, read from a log
//!   ([`Series::from_log`]), from `slosh export --csv` files
//!   ([`Series::from_csv_dir`]), or filled directly.
//! * [`Scene`]: obstacles, workspace, limits from the scenario.
//! * Figures ([`path`], [`position`], [`velocity`], [`sloshing_height`],
//!   [`control_input`], [`estimation_error`], [`all_figures`],
//!   [`open_loop_figures`]): several series overlaid with a legend.
//! * Latency ([`latency_percentiles`], [`hgrm_percentiles`],
//!   [`read_hgrm`]): HdrHistogram-style percentile plots.
//!
//! Files appear whole or not at all (written as `.partial`, renamed).
#![warn(missing_docs)]

mod chart;
mod curves;
mod error;
mod figures;
mod files;
mod latency;
mod legend;
mod plane;
mod read;
mod scene;
mod series;

pub use error::PlotError;
pub use figures::{
    all_figures, control_input, estimation_error, open_loop_figures, position, sloshing_height,
    velocity, FIGURES,
};
pub use files::Canvas;
pub use latency::{hgrm_percentiles, latency_percentiles, parse_hgrm, read_hgrm, HgrmPoint};
pub use plane::path;
pub use scene::Scene;
pub use series::{Series, X0, X1, Y0, Y1};
