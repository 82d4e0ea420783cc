//! slosh-scenario: the TOML scenario format. Defaults are the thesis'
//! Table 4.1 and Chapter 4 gains; [`Scenario::load`] validates every field
//! and reports the first bad one as `file: field: reason`.
#![warn(missing_docs)]

mod inject;
mod law;
mod overrides;
mod types;
mod validate;

pub use inject::{Fault, Inject};
pub use law::Law;
pub use overrides::{Loaded, Override};
pub use types::*;
pub use validate::{bound, load_toml, short_numbers, ScenarioError};
