//! Loading and validation: the first bad field is reported in one line,
//! `file: dotted.field: reason`.

use std::path::Path;

use crate::types::{Obstacle, PlanMethod, Point, Scenario, SilencePolicy, MAX_MOVES};

/// A scenario that cannot be used, with the file, the field and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{file}: {field}: {}", short_numbers(.reason))]
pub struct ScenarioError {
    /// File name as given (or `<string>`).
    pub file: String,
    /// Dotted field path, e.g. `limits.eta_max`.
    pub field: String,
    /// Why it was refused.
    pub reason: String,
}

/// `reason` with every numeral longer than 15 characters written in
/// exponent form (Rust prints 1e300 as 301 digits): `got 1e300`.
pub fn short_numbers(reason: &str) -> String {
    let mut out = String::with_capacity(reason.len());
    let mut rest = reason;
    while let Some(i) = rest.find(|c: char| c.is_ascii_digit()) {
        let run = rest[i..]
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .map_or(rest.len(), |n| i + n);
        out.push_str(&rest[..i]);
        let numeral = &rest[i..run];
        match numeral.parse::<f64>() {
            Ok(v) if numeral.len() > 15 && v.is_finite() => out.push_str(&format!("{v:e}")),
            _ => out.push_str(numeral),
        }
        rest = &rest[run..];
    }
    out.push_str(rest);
    out
}

impl Scenario {
    /// Read, parse and validate a scenario file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let (file, text) = read(path.as_ref())?;
        Self::from_toml(&text, &file)
    }

    /// Parse and validate scenario text; `file` names it in errors.
    pub fn from_toml(text: &str, file: &str) -> Result<Self, ScenarioError> {
        let de = toml::Deserializer::parse(text).map_err(|e| syntax_error(file, text, &e))?;
        let mut s: Scenario =
            serde_path_to_error::deserialize(de).map_err(|e| field_error(file, text, e))?;
        // `goal` may be left out only when the moves say where the run ends.
        let goal_given = toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("goal"));
        if !goal_given {
            match s.moves.last() {
                Some(m) => s.goal = m.goal,
                None => {
                    return Err(ScenarioError {
                        file: file.into(),
                        field: "goal".into(),
                        reason: "required field is missing".into(),
                    })
                }
            }
        }
        s.validate().map_err(|(field, reason)| ScenarioError {
            file: file.into(),
            field,
            reason,
        })?;
        Ok(s)
    }

    /// Check every field; returns (field path, reason) of the first bad one.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let params = slosh_model::Params::from_config(&self.model)
            .map_err(|e| (format!("model.{}", e.field), e.reason))?;
        params
            .check_eta_max(self.limits.eta_max, self.model.wall_height)
            .map_err(|e| (format!("limits.{}", e.field), e.reason))?;
        validate_rest(self, &params)
    }

    /// How far obstacles are grown before planning: container radius plus
    /// the planner's margin (the thesis treats the container as a point).
    pub fn obstacle_inflation(&self) -> f64 {
        self.model.radius + self.planner.margin
    }
}

/// What the code can do: a scenario inside these bounds neither aborts nor
/// hangs (a run preallocates its rows, the plant steps RK4 each period,
/// the planner has a constraint per obstacle and node).
pub mod bound {
    /// Longest transfer time, dwell or settle time (s): 10 min, 600 000
    /// cycles at 1 kHz.
    pub const DURATION_S: f64 = 600.0;
    /// Most RK4 sub-steps of the plant per period.
    pub const PLANT_SUBSTEPS: usize = 1000;
    /// Most obstacles (the time-optimal plan has a half-plane per obstacle
    /// and node).
    pub const OBSTACLES: usize = 64;
    /// Largest scenario or profile file (bytes), checked before reading.
    pub const FILE_BYTES: u64 = 1 << 20;
}

/// The file's name as given and its text, or the one-line error; at most
/// [`bound::FILE_BYTES`] are read (not /dev/zero until memory runs out).
pub(crate) fn read(path: &Path) -> Result<(String, String), ScenarioError> {
    use std::io::Read;
    let file = path.display().to_string();
    let err = |reason: String| ScenarioError {
        file: file.clone(),
        field: "(file)".into(),
        reason,
    };
    let f = std::fs::File::open(path).map_err(|e| err(e.to_string()))?;
    let mut bytes = Vec::new();
    f.take(bound::FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| err(e.to_string()))?;
    if bytes.len() as u64 > bound::FILE_BYTES {
        return Err(err(format!(
            "larger than {} KiB: not a scenario or profile",
            bound::FILE_BYTES >> 10
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| err(format!("not UTF-8 text ({e})")))?;
    Ok((file, text))
}

/// A fixed-length array that refuses extra elements: serde's own array
/// impl stops reading after N, and the rest would be ignored.
pub(crate) fn exact<'de, D, const N: usize>(d: D) -> Result<[f64; N], D::Error>
where
    D: serde::Deserializer<'de>,
{
    use serde::de::Error;
    let v = <Vec<f64> as serde::Deserialize>::deserialize(d)?;
    let n = v.len();
    v.try_into()
        .map_err(|_| D::Error::invalid_length(n, &format!("an array of {N} numbers").as_str()))
}

/// `v` is finite, >= 0 and at most [`bound::DURATION_S`].
fn duration(field: &str, v: f64) -> Result<(), Bad> {
    non_negative(field, v)?;
    if v > bound::DURATION_S {
        return Err(bad(
            field,
            format!("must be at most {} s, got {v}", bound::DURATION_S),
        ));
    }
    Ok(())
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |i| offset - i - 1) + 1;
    (line, col)
}

/// TOML that is not even a document: no field to name, so name the place.
fn syntax_error(file: &str, text: &str, e: &toml::de::Error) -> ScenarioError {
    let field = match e.span() {
        Some(sp) => {
            let (l, c) = line_col(text, sp.start);
            format!("line {l} column {c}")
        }
        None => "(syntax)".into(),
    };
    ScenarioError {
        file: file.into(),
        field,
        reason: one_line(e.message()),
    }
}

/// A document whose fields do not fit the scenario types: name the field.
fn field_error(
    file: &str,
    text: &str,
    e: serde_path_to_error::Error<toml::de::Error>,
) -> ScenarioError {
    let path = e.path().to_string();
    let inner = e.into_inner();
    let msg = one_line(inner.message());
    // The path may or may not already end in the key the message names.
    let join = |name: &str| {
        if path == "." {
            name.to_string()
        } else if path == name || path.ends_with(&format!(".{name}")) {
            path.clone()
        } else {
            format!("{path}.{name}")
        }
    };
    // serde names the missing / unknown key in the message, not in the path.
    let (field, reason) = if let Some(name) = backticked(&msg, "missing field ") {
        (join(name), "required field is missing".to_string())
    } else if let Some(name) = backticked(&msg, "unknown field ") {
        let rest = msg.split_once(", ").map_or("", |(_, r)| r);
        let reason = if rest.is_empty() {
            "unknown field".to_string()
        } else {
            format!("unknown field ({rest})")
        };
        (join(name), reason)
    } else if path == "." {
        let at = inner.span().map(|sp| line_col(text, sp.start));
        match at {
            Some((l, c)) => (format!("line {l} column {c}"), msg),
            None => ("(document)".into(), msg),
        }
    } else {
        (path, msg)
    };
    ScenarioError {
        file: file.into(),
        field,
        reason,
    }
}

/// `name` out of a message that starts with `prefix` followed by `` `name` ``.
fn backticked<'a>(msg: &'a str, prefix: &str) -> Option<&'a str> {
    let rest = msg.strip_prefix(prefix)?.strip_prefix('`')?;
    rest.split_once('`').map(|(name, _)| name)
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

type Bad = (String, String);

fn bad(field: impl Into<String>, reason: impl Into<String>) -> Bad {
    (field.into(), reason.into())
}

fn finite(field: &str, v: f64) -> Result<(), Bad> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(field, format!("must be finite, got {v}")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), Bad> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be > 0, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), Bad> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be >= 0, got {v}")))
    }
}

fn positive_all(field: &str, v: &[f64]) -> Result<(), Bad> {
    v.iter()
        .enumerate()
        .try_for_each(|(i, &x)| positive(&format!("{field}[{i}]"), x))
}

fn non_negative_all(field: &str, v: &[f64]) -> Result<(), Bad> {
    v.iter()
        .enumerate()
        .try_for_each(|(i, &x)| non_negative(&format!("{field}[{i}]"), x))
}

fn point(field: &str, p: Point) -> Result<(), Bad> {
    finite(&format!("{field}.x"), p.x)?;
    finite(&format!("{field}.y"), p.y)
}

fn count_at_least(field: &str, v: u32, min: u32) -> Result<(), Bad> {
    if v >= min {
        Ok(())
    } else {
        Err(bad(field, format!("must be >= {min}, got {v}")))
    }
}

/// Everything after the model and η̄ max: limits, task, planner, control, loop.
pub(crate) fn validate_rest(s: &Scenario, _p: &slosh_model::Params) -> Result<(), Bad> {
    if s.name.is_empty()
        || !s
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
    {
        return Err(bad(
            "name",
            format!(
                "must be non-empty ASCII letters, digits, '-', '_' or '.' (it names run files), got {:?}",
                s.name
            ),
        ));
    }

    // Limits (η̄ max is checked against the geometry in `validate`).
    let l = &s.limits;
    positive_all("limits.u_max", &l.u_max)?;
    positive_all("limits.v_max", &l.v_max)?;
    non_negative("limits.u_hard", l.u_hard)?;
    let u_plan = l.u_max[0].max(l.u_max[1]);
    if l.u_hard > 0.0 && l.u_hard < u_plan {
        return Err(bad(
            "limits.u_hard",
            format!(
                "must be 0 (= 4 x u_max) or >= u_max {u_plan} m/s², else the safety filter vetoes the plan, got {}",
                l.u_hard
            ),
        ));
    }

    if let Some(w) = l.workspace {
        for (f, v) in [
            ("x_min", w.x_min),
            ("x_max", w.x_max),
            ("y_min", w.y_min),
            ("y_max", w.y_max),
        ] {
            finite(&format!("limits.workspace.{f}"), v)?;
        }
        let d = 2.0 * s.model.radius;
        if w.x_max - w.x_min <= d || w.y_max - w.y_min <= d {
            return Err(bad(
                "limits.workspace",
                format!(
                    "must be wider and taller than the container ({d} m across), got {} x {} m",
                    w.x_max - w.x_min,
                    w.y_max - w.y_min
                ),
            ));
        }
    }

    // Planner (before the task: the inflation uses the margin).
    let pl = &s.planner;
    if !(10..=2000).contains(&pl.segments) {
        return Err(bad(
            "planner.segments",
            format!("must be in [10, 2000], got {}", pl.segments),
        ));
    }
    if let Some(t_f) = pl.t_f {
        positive("planner.t_f", t_f)?;
        duration("planner.t_f", t_f)?;
    } else if pl.method == PlanMethod::RestToRest {
        return Err(bad(
            "planner.t_f",
            "required for method rest-to-rest (the transfer time, s)",
        ));
    }
    let r_max = slosh_reference::trajectory::MAX_R2R_ORDER;
    if !(1..=r_max).contains(&pl.r) {
        return Err(bad(
            "planner.r",
            format!("must be in 1..={r_max}, got {}", pl.r),
        ));
    }
    non_negative("planner.margin", pl.margin)?;
    if !(0.0..0.9).contains(&pl.eta_margin) {
        return Err(bad(
            "planner.eta_margin",
            format!(
                "must be in [0, 0.9) (a share of limits.eta_max), got {}",
                pl.eta_margin
            ),
        ));
    }
    positive("planner.replan_lead_s", pl.replan_lead_s)?;

    // Obstacles must be well-formed before anything is tested against them.
    if s.obstacles.len() > bound::OBSTACLES {
        return Err(bad(
            "obstacles",
            format!(
                "at most {} obstacles, got {}",
                bound::OBSTACLES,
                s.obstacles.len()
            ),
        ));
    }
    for (i, o) in s.obstacles.iter().enumerate() {
        let f = format!("obstacles[{i}]");
        match *o {
            Obstacle::Rect {
                x_min,
                x_max,
                y_min,
                y_max,
            } => {
                finite(&format!("{f}.x_min"), x_min)?;
                finite(&format!("{f}.x_max"), x_max)?;
                finite(&format!("{f}.y_min"), y_min)?;
                finite(&format!("{f}.y_max"), y_max)?;
                if x_min >= x_max {
                    return Err(bad(
                        format!("{f}.x_max"),
                        format!("must be > x_min {x_min}, got {x_max}"),
                    ));
                }
                if y_min >= y_max {
                    return Err(bad(
                        format!("{f}.y_max"),
                        format!("must be > y_min {y_min}, got {y_max}"),
                    ));
                }
            }
            Obstacle::Circle { cx, cy, r } => {
                finite(&format!("{f}.cx"), cx)?;
                finite(&format!("{f}.cy"), cy)?;
                positive(&format!("{f}.r"), r)?;
            }
        }
    }

    // Task: start, goal, via, the moves; none of them inside an inflated obstacle.
    point("start", s.start)?;
    let mut points = vec![("start".to_string(), s.start)];
    if s.moves.is_empty() {
        point("goal", s.goal)?;
        if (s.goal.x - s.start.x).hypot(s.goal.y - s.start.y) < 1e-9 {
            return Err(bad(
                "goal",
                format!(
                    "must differ from start ({}, {}), got ({}, {})",
                    s.start.x, s.start.y, s.goal.x, s.goal.y
                ),
            ));
        }
        points.push(("goal".into(), s.goal));
    } else {
        validate_moves(s, &mut points)?;
    }
    if let Some(v) = s.via {
        if !s.moves.is_empty() {
            return Err(bad(
                "via",
                "not with moves (a via point belongs to the single move start -> goal)",
            ));
        }
        point("via", v)?;
        for (name, p) in [("start", s.start), ("goal", s.goal)] {
            if (v.x - p.x).hypot(v.y - p.y) < 1e-9 {
                return Err(bad("via", format!("must differ from {name}")));
            }
        }
        points.push(("via".into(), v));
    }
    let inflate = s.obstacle_inflation();
    for (name, p) in points {
        if let Some(w) = l.workspace {
            let m = w.margin(p, s.model.radius);
            if m < 0.0 {
                return Err(bad(
                    name.as_str(),
                    format!(
                        "({}, {}) puts the container (radius {} m) {:.3} m outside limits.workspace",
                        p.x, p.y, s.model.radius, -m
                    ),
                ));
            }
        }
        for (i, o) in s.obstacles.iter().enumerate() {
            let c = o.clearance(p, inflate);
            if c <= 0.0 {
                return Err(bad(
                    name.as_str(),
                    format!(
                        "({}, {}) is inside obstacles[{i}] grown by {inflate} m (container radius {} + planner.margin {}), {:.3} m deep",
                        p.x, p.y, s.model.radius, s.planner.margin, -c
                    ),
                ));
            }
        }
    }

    // Observer: per channel the error dynamics (3.6) have the characteristic
    // polynomial s^3 + σ1 s^2 + σ2 s + σ3; Routh-Hurwitz: σi > 0 and σ1 σ2 > σ3.
    let e = &s.eso;
    positive_all("eso.sigma", &e.sigma)?;
    positive("eso.delta", e.delta)?;
    let [s1, s2, s3] = e.sigma;
    if s1 * s2 <= s3 {
        return Err(bad(
            "eso.sigma",
            format!(
                "not Hurwitz (3.7): needs sigma[0]*sigma[1] > sigma[2], got {s1}*{s2} = {} <= {s3}",
                s1 * s2
            ),
        ));
    }
    finite("eso.fal_alpha", e.fal_alpha)?;
    if !(e.fal_alpha > 0.0 && e.fal_alpha <= 1.0) {
        return Err(bad(
            "eso.fal_alpha",
            format!("must be in (0, 1], got {}", e.fal_alpha),
        ));
    }
    positive("eso.fal_delta", e.fal_delta)?;

    // Controllers.
    let t = &s.controller.tsmc;
    positive_all("controller.tsmc.k_s", &t.k_s)?;
    positive_all("controller.tsmc.k_p", &t.k_p)?;
    positive_all("controller.tsmc.lambda", &t.lambda)?;
    positive_all("controller.tsmc.mu1", &t.mu1)?;
    positive_all("controller.tsmc.mu2", &t.mu2)?;
    finite("controller.tsmc.alpha", t.alpha)?;
    if !(t.alpha > 0.0 && t.alpha < 1.0) {
        return Err(bad(
            "controller.tsmc.alpha",
            format!("must be in (0, 1), got {}", t.alpha),
        ));
    }
    non_negative("controller.tsmc.boundary_layer", t.boundary_layer)?;
    let m = &s.controller.smc;
    positive_all("controller.smc.lambda", &m.lambda)?;
    positive_all("controller.smc.mu1", &m.mu1)?;
    positive_all("controller.smc.mu2", &m.mu2)?;
    non_negative("controller.smc.boundary_layer", m.boundary_layer)?;
    // Q only has to be positive semi-definite; R must be definite.
    non_negative_all("controller.lqr.q", &s.controller.lqr.q)?;
    positive("controller.lqr.r", s.controller.lqr.r)?;
    let mp = &s.controller.lmpc;
    non_negative_all("controller.lmpc.q", &mp.q)?;
    positive_all("controller.lmpc.r", &mp.r)?;
    if mp.horizon < 1 {
        return Err(bad(
            "controller.lmpc.horizon",
            format!("must be >= 1, got {}", mp.horizon),
        ));
    }
    positive("controller.lmpc.step", mp.step)?;

    // Safety filter.
    non_negative("cbf.c_eps", s.cbf.c_eps)?;
    positive("cbf.alpha", s.cbf.alpha)?;

    // Disturbance.
    non_negative("disturbance.sigma", s.disturbance.sigma)?;
    positive("disturbance.band_hz", s.disturbance.band_hz)?;

    // Loop.
    let lp = &s.loop_;
    finite("loop.rate_hz", lp.rate_hz)?;
    if !(10.0..=20000.0).contains(&lp.rate_hz) {
        return Err(bad(
            "loop.rate_hz",
            format!("must be in [10, 20000] Hz, got {}", lp.rate_hz),
        ));
    }
    if !(1..=bound::PLANT_SUBSTEPS).contains(&lp.plant_substeps) {
        return Err(bad(
            "loop.plant_substeps",
            format!(
                "must be in [1, {}], got {}",
                bound::PLANT_SUBSTEPS,
                lp.plant_substeps
            ),
        ));
    }
    duration("loop.settle_s", lp.settle_s)?;
    positive("loop.goal_tolerance_m", lp.goal_tolerance_m)?;

    // Faults.
    let f = &s.faults;
    count_at_least(
        "faults.controller_timeout_cycles",
        f.controller_timeout_cycles,
        1,
    )?;
    count_at_least(
        "faults.observer_timeout_cycles",
        f.observer_timeout_cycles,
        1,
    )?;
    count_at_least("faults.safety_timeout_cycles", f.safety_timeout_cycles, 1)?;
    count_at_least("faults.swap_warmup_cycles", f.swap_warmup_cycles, 1)?;
    if let SilencePolicy::SwapTo(law) = &f.on_controller_silent {
        if law.parse::<crate::Law>().is_err() {
            return Err(bad(
                "faults.on_controller_silent",
                format!("swap-to must name one of tsmc, smc, lqr, lmpc, got {law:?}"),
            ));
        }
    }
    Ok(())
}

/// The moves: at most [`MAX_MOVES`], each goal finite and away from the
/// previous one, dwells finite and >= 0 (the last one 0), and `goal` the
/// last move's; each move's goal is added to `points` (checked against
/// the workspace and the obstacles with start).
fn validate_moves(s: &Scenario, points: &mut Vec<(String, Point)>) -> Result<(), Bad> {
    if s.moves.len() > MAX_MOVES {
        return Err(bad(
            "moves",
            format!(
                "at most {MAX_MOVES} moves (the plans a run holds at once), got {}",
                s.moves.len()
            ),
        ));
    }
    let mut prev = ("start".to_string(), s.start);
    let last = s.moves.len() - 1;
    for (i, m) in s.moves.iter().enumerate() {
        let f = format!("moves[{i}]");
        point(&format!("{f}.goal"), m.goal)?;
        let dwell = format!("{f}.dwell_s");
        duration(&dwell, m.dwell_s)?;
        if i == last && m.dwell_s > 0.0 {
            return Err(bad(
                dwell,
                format!(
                    "must be 0 for the last move (loop.settle_s follows it), got {}",
                    m.dwell_s
                ),
            ));
        }
        if (m.goal.x - prev.1.x).hypot(m.goal.y - prev.1.y) < 1e-9 {
            return Err(bad(
                format!("{f}.goal"),
                format!(
                    "must differ from {} ({}, {}), the phase's start",
                    prev.0, prev.1.x, prev.1.y
                ),
            ));
        }
        prev = (format!("{f}.goal"), m.goal);
        points.push(prev.clone());
    }
    let end = s.moves[last].goal;
    if s.goal != end {
        return Err(bad(
            "goal",
            format!(
                "with moves, leave it out or give the last move's goal ({}, {}), where the run ends; got ({}, {})",
                end.x, end.y, s.goal.x, s.goal.y
            ),
        ));
    }
    Ok(())
}

/// Read and parse a TOML file into `T` (a part of a scenario, a launch
/// profile); errors as `path: field: reason`, the path as given.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ScenarioError> {
    let (file, text) = read(path)?;
    let de = toml::Deserializer::parse(&text).map_err(|e| syntax_error(&file, &text, &e))?;
    serde_path_to_error::deserialize(de).map_err(|e| field_error(&file, &text, e))
}

impl crate::Controllers {
    /// Read a gains file (the `[controller]` table of a scenario: `[tsmc]`,
    /// `[smc]`, ... tables); errors as `path: controller.field: reason`.
    /// The values are checked where the laws are built (slosh-control).
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        load_toml(path.as_ref()).map_err(|mut err: ScenarioError| {
            let located = err.field.starts_with("line ") || err.field.starts_with('(');
            // A file that cannot be read has no field to prefix.
            if !located && !err.field.is_empty() {
                err.field = format!("controller.{}", err.field);
            }
            err
        })
    }
}
