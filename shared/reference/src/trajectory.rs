//! The planned trajectory: a fixed-capacity, plain-old-data description of the
//! flat output z(t) of both axes plus the model constants it was planned with,
//! so that it can be published once as one shared-memory sample and evaluated
//! anywhere without allocation.

use serde::{Deserialize, Serialize};
use slosh_model::{RefPoint, Reference};

use crate::flat::{FlatDerivs, FlatModel};
use crate::polynomial::{compose4, r2r_eval, via_eval};
use crate::TrajectoryError;

/// Most piecewise-polynomial segments a trajectory can hold.
pub const MAX_SEGMENTS: usize = 2048;
/// Highest rest-to-rest order r (beyond it A_r2r is too ill-conditioned for f64).
pub const MAX_R2R_ORDER: usize = 10;
/// Capacity of the rest-to-rest coefficient array (r + 2 used).
pub const MAX_R2R_COEFFS: usize = MAX_R2R_ORDER + 2;
/// Layout version carried in every sample; bump when the layout changes.
pub const TRAJECTORY_VERSION: u32 = 3;

/// `kind`: N segments of the flat output, each a quartic in local time
/// (snap held constant: the zero-order hold of (2.63)).
pub const KIND_SEGMENTS: u32 = 1;
/// `kind`: one rest-to-rest polynomial (2.56) over [0, t_f].
pub const KIND_R2R: u32 = 2;
/// `path_kind`: z2 moves with z1 on the straight line (2.58).
pub const PATH_STRAIGHT: u32 = 0;
/// `path_kind`: z2 = f(z1) is the via-point cubic (2.60).
pub const PATH_VIA: u32 = 1;
/// `flat_map`: the per-axis cubic (2.32)-(2.33).
pub const FLAT_PER_AXIS: u32 = 0;
/// `flat_map`: the straight-line flat output (2.44)-(2.50) along `line_dir`.
pub const FLAT_LINE: u32 = 1;
/// Relative tolerance of "on the line" (to the move's length).
pub const LINE_TOL: f64 = 1e-9;

/// A planned motion, `#[repr(C)]` plain old data (only u32/f64 and arrays).
///
/// For `KIND_SEGMENTS`, segment k covers [breaks[k], breaks[k+1]] and
/// `seg[k][axis] = [z, ż, z̈, z⁽³⁾, z⁽⁴⁾]` at its start, z⁽⁴⁾ constant on it.
/// For `KIND_R2R`, z1 = start + (goal − start) p(t/t_f) with p from
/// `r2r_alpha`, and z2 likewise or through the via cubic `path_c`.
/// Local time is t − t0: a first plan has t0 = 0, a replan starts at its
/// switch time t0 on the run's clock. Before t0 it holds the start at
/// rest, after t0 + t_f the goal at rest.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Trajectory {
    /// [`TRAJECTORY_VERSION`].
    pub version: u32,
    /// [`KIND_SEGMENTS`] or [`KIND_R2R`].
    pub kind: u32,
    /// Segments in use (KIND_SEGMENTS), ≤ [`MAX_SEGMENTS`].
    pub n_segments: u32,
    /// Rest-to-rest order r (KIND_R2R).
    pub r2r_order: u32,
    /// [`PATH_STRAIGHT`] or [`PATH_VIA`] (KIND_R2R).
    pub path_kind: u32,
    /// [`FLAT_PER_AXIS`] or [`FLAT_LINE`] (also keeps the f64s 8-byte
    /// aligned without implicit padding).
    pub flat_map: u32,
    /// ω1 the plan was made with (rad/s).
    pub omega1: f64,
    /// ζ1 the plan was made with.
    pub zeta1: f64,
    /// β = ω1⁴/g² (1/m²).
    pub beta: f64,
    /// Height gain of (2.16), η̄ = eta_gain · r1.
    pub eta_gain: f64,
    /// Unit direction of the move (FLAT_LINE), else zero.
    pub line_dir: [f64; 2],
    /// Duration t_f (s).
    pub t_f: f64,
    /// Start time on the run's clock (s): 0 for the first plan, the switch
    /// time of a replan.
    pub t0: f64,
    /// Container position at the start (m): at rest for a first plan, the
    /// reference position at the switch for a replan.
    pub start: [f64; 2],
    /// Container position at rest at the goal (m).
    pub goal: [f64; 2],
    /// α_0..α_{r+1} of (2.56) (KIND_R2R).
    pub r2r_alpha: [f64; MAX_R2R_COEFFS],
    /// [c0, c1, c2] of the via cubic g(s) = c0 s + c1 s² + c2 s³ (m) (PATH_VIA).
    pub path_c: [f64; 3],
    /// Segment boundaries (s), `n_segments + 1` used (KIND_SEGMENTS).
    pub breaks: [f64; MAX_SEGMENTS + 1],
    /// Flat output derivatives at each segment start, per axis.
    pub seg: [[FlatDerivs; 2]; MAX_SEGMENTS],
}

impl std::fmt::Debug for Trajectory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trajectory")
            .field("kind", &self.kind)
            .field("n_segments", &self.n_segments)
            .field("t_f", &self.t_f)
            .field("t0", &self.t0)
            .field("start", &self.start)
            .field("goal", &self.goal)
            .finish_non_exhaustive()
    }
}

impl PartialEq for Trajectory {
    fn eq(&self, o: &Self) -> bool {
        TrajectoryData::from(self) == TrajectoryData::from(o)
    }
}

impl Trajectory {
    /// An empty trajectory (kind 0, invalid until filled) on the heap.
    pub fn boxed_zeroed() -> Box<Self> {
        // Built field by field on the heap would need unsafe; 180 kB on the stack is fine.
        Box::new(Self {
            version: TRAJECTORY_VERSION,
            kind: 0,
            n_segments: 0,
            r2r_order: 0,
            path_kind: 0,
            flat_map: FLAT_PER_AXIS,
            omega1: 0.0,
            zeta1: 0.0,
            beta: 0.0,
            eta_gain: 0.0,
            line_dir: [0.0; 2],
            t_f: 0.0,
            t0: 0.0,
            start: [0.0; 2],
            goal: [0.0; 2],
            r2r_alpha: [0.0; MAX_R2R_COEFFS],
            path_c: [0.0; 3],
            breaks: [0.0; MAX_SEGMENTS + 1],
            seg: [[[0.0; 5]; 2]; MAX_SEGMENTS],
        })
    }

    /// The model constants it carries.
    #[inline]
    pub fn model(&self) -> FlatModel {
        FlatModel {
            omega1: self.omega1,
            zeta1: self.zeta1,
            beta: self.beta,
            eta_gain: self.eta_gain,
            line: (self.flat_map == FLAT_LINE).then_some(self.line_dir),
        }
    }

    pub(crate) fn set_model(&mut self, m: &FlatModel) {
        self.omega1 = m.omega1;
        self.zeta1 = m.zeta1;
        self.beta = m.beta;
        self.eta_gain = m.eta_gain;
        (self.flat_map, self.line_dir) = match m.line {
            Some(d) => (FLAT_LINE, d),
            None => (FLAT_PER_AXIS, [0.0; 2]),
        };
    }

    /// A rest-to-rest trajectory (2.56) of order r on a straight line or,
    /// with `via_c`, on the via cubic.
    pub fn r2r(
        model: &FlatModel,
        start: [f64; 2],
        goal: [f64; 2],
        t_f: f64,
        r: usize,
        alpha: &[f64],
        via_c: Option<[f64; 3]>,
    ) -> Result<Box<Self>, TrajectoryError> {
        if alpha.len() != r + 2 || alpha.len() > MAX_R2R_COEFFS {
            return Err(TrajectoryError::Invalid {
                field: "planner.r",
                reason: format!("{} coefficients for order r = {r}", alpha.len()),
            });
        }
        let mut tr = Self::boxed_zeroed();
        tr.kind = KIND_R2R;
        tr.set_model(model);
        tr.t_f = t_f;
        tr.start = start;
        tr.goal = goal;
        tr.r2r_order = r as u32;
        tr.r2r_alpha[..alpha.len()].copy_from_slice(alpha);
        if let Some(c) = via_c {
            tr.path_kind = PATH_VIA;
            tr.path_c = c;
        }
        tr.validate()?;
        Ok(tr)
    }

    /// Segments of the flat output: `breaks.len() == nodes.len() + 1`.
    pub fn segments(
        model: &FlatModel,
        start: [f64; 2],
        goal: [f64; 2],
        breaks: &[f64],
        seg: &[[FlatDerivs; 2]],
    ) -> Result<Box<Self>, TrajectoryError> {
        let n = seg.len();
        if n == 0 || n > MAX_SEGMENTS || breaks.len() != n + 1 {
            return Err(TrajectoryError::Invalid {
                field: "planner.segments",
                reason: format!("must be in 1..={MAX_SEGMENTS}, got {n}"),
            });
        }
        let mut tr = Self::boxed_zeroed();
        tr.kind = KIND_SEGMENTS;
        tr.set_model(model);
        tr.n_segments = n as u32;
        tr.t_f = breaks[n] - breaks[0];
        tr.start = start;
        tr.goal = goal;
        for (i, b) in breaks.iter().enumerate() {
            tr.breaks[i] = b - breaks[0];
        }
        tr.seg[..n].copy_from_slice(seg);
        tr.validate()?;
        Ok(tr)
    }

    /// Check a received sample: layout version, kind, counts, finiteness,
    /// increasing breaks, physical model constants.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        let bad = |m: String| Err(TrajectoryError::Malformed(m));
        if self.version != TRAJECTORY_VERSION {
            return bad(format!(
                "version {} (expected {TRAJECTORY_VERSION})",
                self.version
            ));
        }
        for (name, v) in [
            ("omega1", self.omega1),
            ("eta_gain", self.eta_gain),
            ("t_f", self.t_f),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} must be finite and > 0, got {v}"));
            }
        }
        for (name, v) in [("zeta1", self.zeta1), ("beta", self.beta)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if !(self.t0.is_finite() && self.t0 >= 0.0) {
            return bad(format!("t0 must be finite and >= 0, got {}", self.t0));
        }
        if !self.start.iter().chain(&self.goal).all(|v| v.is_finite()) {
            return bad("start/goal not finite".into());
        }
        if let Some(m) = self.line_mismatch() {
            return bad(m);
        }
        match self.kind {
            KIND_SEGMENTS => {
                let n = self.n_segments as usize;
                if n == 0 || n > MAX_SEGMENTS {
                    return bad(format!("n_segments {n} not in 1..={MAX_SEGMENTS}"));
                }
                if self.breaks[0] != 0.0 {
                    return bad("breaks[0] must be 0".into());
                }
                for k in 0..n {
                    if self.breaks[k + 1].partial_cmp(&self.breaks[k])
                        != Some(std::cmp::Ordering::Greater)
                        || !self.breaks[k + 1].is_finite()
                    {
                        return bad(format!("breaks not increasing at {k}"));
                    }
                }
                if (self.breaks[n] - self.t_f).abs() > 1e-9 * self.t_f {
                    return bad("breaks[n] != t_f".into());
                }
                if !self.seg[..n]
                    .iter()
                    .flatten()
                    .flatten()
                    .all(|v| v.is_finite())
                {
                    return bad("segment data not finite".into());
                }
            }
            KIND_R2R => {
                let r = self.r2r_order as usize;
                if r == 0 || r > MAX_R2R_ORDER {
                    return bad(format!("r2r_order {r} not in 1..={MAX_R2R_ORDER}"));
                }
                if !self.r2r_alpha[..r + 2].iter().all(|v| v.is_finite()) {
                    return bad("r2r coefficients not finite".into());
                }
                match self.path_kind {
                    PATH_STRAIGHT => {}
                    PATH_VIA => {
                        if !self.path_c.iter().all(|v| v.is_finite()) {
                            return bad("via cubic not finite".into());
                        }
                        if (self.goal[0] - self.start[0]).abs() < 1e-9 {
                            return bad("via path needs goal.x != start.x".into());
                        }
                    }
                    k => return bad(format!("unknown path_kind {k}")),
                }
            }
            k => return bad(format!("unknown kind {k}")),
        }
        Ok(())
    }

    /// Why a FLAT_LINE trajectory is not one (None: it is, or is per axis):
    /// a unit direction, and the goal, the via cubic and every segment's
    /// start on the line through the start.
    fn line_mismatch(&self) -> Option<String> {
        let d = match self.flat_map {
            FLAT_PER_AXIS => return None,
            FLAT_LINE => self.line_dir,
            k => return Some(format!("unknown flat_map {k}")),
        };
        if !(d[0].is_finite() && d[1].is_finite() && (d[0].hypot(d[1]) - 1.0).abs() <= 1e-9) {
            return Some(format!("line_dir {d:?} is not a unit vector"));
        }
        let len = (self.goal[0] - self.start[0]).hypot(self.goal[1] - self.start[1]);
        let off = |p: [f64; 2]| (p[1] - self.start[1]) * d[0] - (p[0] - self.start[0]) * d[1];
        let tol = LINE_TOL * len.max(1e-3);
        let far = |p: [f64; 2]| off(p).abs() > tol;
        if far(self.goal) {
            return Some("goal is off line_dir".into());
        }
        let n = (self.n_segments as usize).min(MAX_SEGMENTS);
        let via_bends = self.kind == KIND_R2R
            && self.path_kind == PATH_VIA
            && self.path_c.iter().any(|c| c.abs() > tol);
        if via_bends
            || (self.kind == KIND_SEGMENTS && self.seg[..n].iter().any(|s| far([s[0][0], s[1][0]])))
        {
            return Some("the path leaves line_dir".into());
        }
        None
    }

    /// Flat output of both axes at time t (s, run clock), derivatives 0..4.
    #[inline]
    pub fn flat_at(&self, t: f64) -> (FlatDerivs, FlatDerivs) {
        let t = t - self.t0;
        let rest = |p: [f64; 2]| ([p[0], 0.0, 0.0, 0.0, 0.0], [p[1], 0.0, 0.0, 0.0, 0.0]);
        if t.is_nan() || t <= 0.0 {
            return rest(self.start);
        }
        if t >= self.t_f {
            return rest(self.goal);
        }
        match self.kind {
            KIND_SEGMENTS => {
                let n = self.n_segments as usize;
                let k = self.breaks[1..n].partition_point(|&b| b <= t);
                let tau = t - self.breaks[k];
                let s = &self.seg[k];
                (taylor4(&s[0], tau), taylor4(&s[1], tau))
            }
            KIND_R2R => {
                let r = self.r2r_order as usize;
                let alpha = &self.r2r_alpha[..r + 2];
                let mut p = r2r_eval(alpha, r, t / self.t_f);
                // d/dt = (1/t_f) d/dτ.
                let mut sc = 1.0;
                for v in p.iter_mut().skip(1) {
                    sc /= self.t_f;
                    *v *= sc;
                }
                let dx = self.goal[0] - self.start[0];
                let dy = self.goal[1] - self.start[1];
                let mut zx = [0.0; 5];
                for m in 0..5 {
                    zx[m] = dx * p[m];
                }
                zx[0] += self.start[0];
                let zy = if self.path_kind == PATH_VIA {
                    // s(t) = p(t) is z1 normalised; z2 = y_i + g(s(t)).
                    let g = via_eval(&self.path_c, p[0]);
                    let mut zy = compose4(&g, &p);
                    zy[0] += self.start[1];
                    zy
                } else {
                    let mut zy = [0.0; 5];
                    for m in 0..5 {
                        zy[m] = dy * p[m];
                    }
                    zy[0] += self.start[1];
                    zy
                };
                (zx, zy)
            }
            _ => rest(self.start),
        }
    }
}

/// Derivatives 0..4 of a quartic given by its Taylor data at τ = 0.
#[inline]
pub(crate) fn taylor4(d: &FlatDerivs, tau: f64) -> FlatDerivs {
    let t2 = tau * tau / 2.0;
    let t3 = tau * t2 / 3.0;
    let t4 = tau * t3 / 4.0;
    [
        d[0] + d[1] * tau + d[2] * t2 + d[3] * t3 + d[4] * t4,
        d[1] + d[2] * tau + d[3] * t2 + d[4] * t3,
        d[2] + d[3] * tau + d[4] * t2,
        d[3] + d[4] * tau,
        d[4],
    ]
}

impl Reference for Trajectory {
    #[inline]
    fn at(&self, t: f64) -> RefPoint {
        let (zx, zy) = self.flat_at(t);
        self.model().ref_point(t, &zx, &zy)
    }

    /// When the move ends on the run's clock, t0 + t_f.
    fn duration(&self) -> f64 {
        self.t0 + self.t_f
    }
}

/// The serialisable mirror of [`Trajectory`]: only the used part, in Vecs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryData {
    /// Layout version.
    pub version: u32,
    /// Kind.
    pub kind: u32,
    /// Rest-to-rest order.
    pub r2r_order: u32,
    /// Path kind.
    pub path_kind: u32,
    /// Model constants.
    pub model: FlatModel,
    /// Duration (s).
    pub t_f: f64,
    /// Start time on the run's clock (s).
    #[serde(default)]
    pub t0: f64,
    /// Start (m).
    pub start: [f64; 2],
    /// Goal (m).
    pub goal: [f64; 2],
    /// Rest-to-rest coefficients.
    pub r2r_alpha: Vec<f64>,
    /// Via cubic.
    pub path_c: [f64; 3],
    /// Segment boundaries.
    pub breaks: Vec<f64>,
    /// Segment data.
    pub seg: Vec<[FlatDerivs; 2]>,
}

impl From<&Trajectory> for TrajectoryData {
    fn from(t: &Trajectory) -> Self {
        let n = (t.n_segments as usize).min(MAX_SEGMENTS);
        let (nb, nr) = if t.kind == KIND_SEGMENTS {
            (n + 1, 0)
        } else {
            (0, (t.r2r_order as usize + 2).min(MAX_R2R_COEFFS))
        };
        Self {
            version: t.version,
            kind: t.kind,
            r2r_order: t.r2r_order,
            path_kind: t.path_kind,
            model: t.model(),
            t_f: t.t_f,
            t0: t.t0,
            start: t.start,
            goal: t.goal,
            r2r_alpha: t.r2r_alpha[..nr].to_vec(),
            path_c: t.path_c,
            breaks: t.breaks[..nb].to_vec(),
            seg: t.seg[..n.min(nb.saturating_sub(1))].to_vec(),
        }
    }
}

impl TryFrom<&TrajectoryData> for Box<Trajectory> {
    type Error = TrajectoryError;
    fn try_from(d: &TrajectoryData) -> Result<Self, TrajectoryError> {
        if d.breaks.len() > MAX_SEGMENTS + 1
            || d.seg.len() > MAX_SEGMENTS
            || d.r2r_alpha.len() > MAX_R2R_COEFFS
        {
            return Err(TrajectoryError::Malformed("arrays exceed capacity".into()));
        }
        let mut t = Trajectory::boxed_zeroed();
        t.version = d.version;
        t.kind = d.kind;
        t.r2r_order = d.r2r_order;
        t.path_kind = d.path_kind;
        t.set_model(&d.model);
        t.t_f = d.t_f;
        t.t0 = d.t0;
        t.start = d.start;
        t.goal = d.goal;
        t.r2r_alpha[..d.r2r_alpha.len()].copy_from_slice(&d.r2r_alpha);
        t.path_c = d.path_c;
        t.breaks[..d.breaks.len()].copy_from_slice(&d.breaks);
        t.seg[..d.seg.len()].copy_from_slice(&d.seg);
        t.n_segments = d.seg.len() as u32;
        if d.kind == KIND_SEGMENTS && d.breaks.len() != d.seg.len() + 1 {
            return Err(TrajectoryError::Malformed(
                "breaks must have one more entry than seg".into(),
            ));
        }
        t.validate()?;
        Ok(t)
    }
}

impl Serialize for Trajectory {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        TrajectoryData::from(self).serialize(s)
    }
}

impl<'de> Deserialize<'de> for Trajectory {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let data = TrajectoryData::deserialize(d)?;
        let b: Box<Trajectory> = (&data).try_into().map_err(serde::de::Error::custom)?;
        Ok(*b)
    }
}
