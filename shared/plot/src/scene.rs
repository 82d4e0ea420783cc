//! What a run moved through: obstacles, workspace, start and goal, limits,
//! from the scenario (the log's header carries its text).

use std::path::Path;

use slosh_model::Params;
use slosh_scenario::{Obstacle, Scenario, Workspace};

use crate::PlotError;

/// The scene shared by the series of a figure (SI units).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scene {
    /// Keep-out regions of the container centre, as written.
    pub obstacles: Vec<Obstacle>,
    /// How far they are grown for the planner: container radius R plus the
    /// planner's margin (m); 0 draws only the obstacles as written.
    pub inflate: f64,
    /// The rig's travel, if the scenario bounds it.
    pub workspace: Option<Workspace>,
    /// Container start (m).
    pub start: Option<[f64; 2]>,
    /// Container goal (m).
    pub goal: Option<[f64; 2]>,
    /// Via point of the path (2.59)-(2.61), if any (m).
    pub via: Option<[f64; 2]>,
    /// η̄ max (m); drawn as a limit line when > 0.
    pub eta_max: f64,
    /// Container acceleration bound per axis (m/s²); drawn when > 0.
    pub u_max: [f64; 2],
}

impl Scene {
    /// The scene of a scenario.
    pub fn from_scenario(s: &Scenario) -> Self {
        let p = |p: slosh_scenario::Point| [p.x, p.y];
        Self {
            obstacles: s.obstacles.clone(),
            inflate: s.obstacle_inflation(),
            workspace: s.limits.workspace,
            start: Some(p(s.start)),
            goal: Some(p(s.goal)),
            via: s.via.map(p),
            eta_max: s.limits.eta_max,
            u_max: s.limits.u_max,
        }
    }

    /// The scene of a recorded run (from its header only).
    pub fn from_log(path: &Path) -> Result<Self, PlotError> {
        Ok(Self::from_scenario(&scenario_of_log(path)?))
    }
}

/// The scenario a log was recorded with.
pub(crate) fn scenario_of_log(path: &Path) -> Result<Scenario, PlotError> {
    let r = slosh_record::Reader::open(path).map_err(|e| PlotError::read(path, reason(e)))?;
    scenario_of_header(path, r.header())
}

pub(crate) fn scenario_of_header(
    path: &Path,
    h: &slosh_record::Header,
) -> Result<Scenario, PlotError> {
    Scenario::from_toml(&h.scenario_text, &h.scenario_path)
        .map_err(|e| PlotError::read(path, format!("the scenario in its header: {e}")))
}

/// The model parameters of a scenario (validated scenarios always have them).
pub(crate) fn params(s: &Scenario, path: &Path) -> Result<Params, PlotError> {
    Params::from_config(&s.model)
        .map_err(|e| PlotError::read(path, format!("model.{}: {}", e.field, e.reason)))
}

/// A record error's reason without the path it already names.
pub(crate) fn reason(e: slosh_record::RecordError) -> String {
    match e {
        slosh_record::RecordError::Io { source, .. } => source.to_string(),
        slosh_record::RecordError::Format { reason, .. } => reason,
        slosh_record::RecordError::Out(e) => e.reason,
    }
}
