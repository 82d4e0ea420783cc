//! Obstacle geometry for the planner: inflated obstacles as a convex core
//! grown by a radius, separating half-planes between a chord and an obstacle
//! (the linearised keep-out constraints), and a collision-free polyline from a
//! visibility graph (the first iterate of the sequential convexification).

use slosh_scenario::Obstacle;

/// 2D point/vector.
pub type P2 = [f64; 2];

#[inline]
fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}
#[inline]
fn dot(a: P2, b: P2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
#[inline]
fn norm(a: P2) -> f64 {
    a[0].hypot(a[1])
}

/// An obstacle grown by `rho`: the set of points within `rho` of the core
/// (a rectangle, or the centre point of a circle). Matches
/// [`Obstacle::clearance`]: a rectangle grows into a larger box (square
/// corners, the core itself with rho = 0), a circle into a larger circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inflated {
    /// Core rectangle [x_min, x_max, y_min, y_max] (a point for a circle).
    pub core: [f64; 4],
    /// Growth radius (m): inflation, plus the circle's own radius.
    pub rho: f64,
}

/// A half-plane n·p ≥ d (|n| = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfPlane {
    /// Unit normal pointing away from the obstacle.
    pub n: P2,
    /// Offset.
    pub d: f64,
}

impl Inflated {
    /// Grow a scenario obstacle by `inflate` (m).
    pub fn new(o: &Obstacle, inflate: f64) -> Self {
        match *o {
            Obstacle::Rect {
                x_min,
                x_max,
                y_min,
                y_max,
            } => Self {
                // Grown as a box (square corners), as Obstacle::clearance measures it.
                core: [
                    x_min - inflate,
                    x_max + inflate,
                    y_min - inflate,
                    y_max + inflate,
                ],
                rho: 0.0,
            },
            Obstacle::Circle { cx, cy, r } => Self {
                core: [cx, cx, cy, cy],
                rho: r + inflate,
            },
        }
    }

    /// Closest point of the core to p.
    #[inline]
    pub fn project_core(&self, p: P2) -> P2 {
        [
            p[0].clamp(self.core[0], self.core[1]),
            p[1].clamp(self.core[2], self.core[3]),
        ]
    }

    /// Signed clearance of p (negative inside the grown set; inside the core
    /// it is measured to the nearest face, minus rho).
    pub fn clearance(&self, p: P2) -> f64 {
        let c = self.project_core(p);
        let d = norm(sub(p, c));
        if d > 0.0 {
            d - self.rho
        } else {
            let pen = (p[0] - self.core[0])
                .min(self.core[1] - p[0])
                .min(p[1] - self.core[2])
                .min(self.core[3] - p[1]);
            -pen - self.rho
        }
    }

    /// Closest points (on the segment, on the core) of the segment [a, b].
    pub fn closest_to_segment(&self, a: P2, b: P2) -> (P2, P2) {
        let mut best = (a, self.project_core(a));
        let mut bd = norm(sub(best.0, best.1));
        let mut try_pair = |s: P2, c: P2| {
            let d = norm(sub(s, c));
            if d < bd {
                bd = d;
                best = (s, c);
            }
        };
        try_pair(b, self.project_core(b));
        let ab = sub(b, a);
        let l2 = dot(ab, ab);
        let [x0, x1, y0, y1] = self.core;
        for c in [[x0, y0], [x0, y1], [x1, y0], [x1, y1]] {
            let t = if l2 > 0.0 {
                (dot(sub(c, a), ab) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let s = [a[0] + t * ab[0], a[1] + t * ab[1]];
            try_pair(s, self.project_core(s));
        }
        // A segment crossing the rectangle without a vertex inside and without
        // covering a corner: closest points are then zero distance apart.
        if bd > 0.0 && self.segment_hits_core(a, b) {
            let m = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            best = (m, m);
        }
        best
    }

    fn segment_hits_core(&self, a: P2, b: P2) -> bool {
        // Liang-Barsky clip of the segment against the core box.
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        let d = sub(b, a);
        let [x0, x1, y0, y1] = self.core;
        for (p, q) in [
            (-d[0], a[0] - x0),
            (d[0], x1 - a[0]),
            (-d[1], a[1] - y0),
            (d[1], y1 - a[1]),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
            }
        }
        t0 <= t1
    }

    /// The separating half-plane of the chord [a, b] and the grown obstacle:
    /// through the closest core point, normal to the closest-point direction,
    /// shifted out by rho. The whole chord lies in it when it clears the
    /// obstacle, so the previous iterate stays feasible after re-linearising.
    pub fn separating(&self, a: P2, b: P2) -> HalfPlane {
        let (s, c) = self.closest_to_segment(a, b);
        let d = sub(s, c);
        let l = norm(d);
        let n = if l > 1e-12 {
            [d[0] / l, d[1] / l]
        } else {
            // The chord touches the core: leave through the nearest face.
            let m = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let [x0, x1, y0, y1] = self.core;
            let faces = [
                (m[0] - x0, [-1.0, 0.0]),
                (x1 - m[0], [1.0, 0.0]),
                (m[1] - y0, [0.0, -1.0]),
                (y1 - m[1], [0.0, 1.0]),
            ];
            let mut f = faces[0];
            for g in faces {
                if g.0 < f.0 {
                    f = g;
                }
            }
            f.1
        };
        // Support of the core in direction n, plus rho.
        let [x0, x1, y0, y1] = self.core;
        let sup = if n[0] >= 0.0 { n[0] * x1 } else { n[0] * x0 }
            + if n[1] >= 0.0 { n[1] * y1 } else { n[1] * y0 };
        HalfPlane {
            n,
            d: sup + self.rho,
        }
    }

    /// Points around the grown obstacle, further out by `extra`, whose
    /// connecting polygon stays outside it (for the visibility graph).
    fn ring(&self, extra: f64) -> Vec<P2> {
        let rr = (self.rho + extra) / (std::f64::consts::PI / 8.0).cos();
        let [x0, x1, y0, y1] = self.core;
        let mut v = Vec::new();
        for (cx, cy, a0) in [
            (x1, y1, 0.0f64),
            (x0, y1, 90.0),
            (x0, y0, 180.0),
            (x1, y0, 270.0),
        ] {
            for da in [0.0, 45.0, 90.0] {
                let a = (a0 + da).to_radians();
                v.push([cx + rr * a.cos(), cy + rr * a.sin()]);
            }
        }
        v
    }
}

/// Shortest collision-free polyline from `a` to `b` around the obstacles
/// (visibility graph on rings `extra` outside them, Dijkstra), through
/// points inside `bounds` ([x_min, x_max, y_min, y_max]) if given. `None` if
/// the goal is walled off.
pub fn visibility_path(
    a: P2,
    b: P2,
    obs: &[Inflated],
    extra: f64,
    bounds: Option<[f64; 4]>,
) -> Option<Vec<P2>> {
    let inside = |p: P2| {
        bounds.is_none_or(|[x0, x1, y0, y1]| p[0] >= x0 && p[0] <= x1 && p[1] >= y0 && p[1] <= y1)
    };
    // A start already close to an obstacle (a replan from a plan that hugs
    // it) may leave along edges that come no closer than it already is.
    let clear = |p: P2, q: P2| {
        obs.iter().all(|o| {
            let (s, c) = o.closest_to_segment(p, q);
            let need = o.rho + 0.5 * extra;
            let need = if p == a {
                let (s0, c0) = o.closest_to_segment(a, a);
                need.min(norm(sub(s0, c0)) - 1e-9)
            } else {
                need
            };
            norm(sub(s, c)) > need
        })
    };
    let mut nodes = vec![a, b];
    for o in obs {
        for p in o.ring(extra) {
            if inside(p) && obs.iter().all(|q| q.clearance(p) > 0.75 * extra) {
                nodes.push(p);
            }
        }
    }
    let n = nodes.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut done = vec![false; n];
    dist[0] = 0.0;
    for _ in 0..n {
        let mut u = usize::MAX;
        for i in 0..n {
            if !done[i] && dist[i].is_finite() && (u == usize::MAX || dist[i] < dist[u]) {
                u = i;
            }
        }
        if u == usize::MAX || u == 1 {
            break;
        }
        done[u] = true;
        for v in 0..n {
            if !done[v] && v != u {
                let d = dist[u] + norm(sub(nodes[v], nodes[u]));
                if d < dist[v] && clear(nodes[u], nodes[v]) {
                    dist[v] = d;
                    prev[v] = u;
                }
            }
        }
    }
    if !dist[1].is_finite() {
        return None;
    }
    let mut path = vec![b];
    let mut i = 1;
    while prev[i] != usize::MAX {
        i = prev[i];
        path.push(nodes[i]);
    }
    path.reverse();
    Some(path)
}

/// `n + 1` points spread evenly by arc length along a polyline.
pub fn resample(poly: &[P2], n: usize) -> Vec<P2> {
    let mut cum = vec![0.0];
    for w in poly.windows(2) {
        cum.push(cum.last().copied().unwrap_or(0.0) + norm(sub(w[1], w[0])));
    }
    let total = cum.last().copied().unwrap_or(0.0);
    (0..=n)
        .map(|k| {
            let s = total * k as f64 / n as f64;
            let i = cum
                .partition_point(|&c| c <= s)
                .clamp(1, poly.len().max(2) - 1);
            if poly.len() < 2 {
                return poly[0];
            }
            let (s0, s1) = (cum[i - 1], cum[i]);
            let t = if s1 > s0 {
                ((s - s0) / (s1 - s0)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            [
                poly[i - 1][0] + t * (poly[i][0] - poly[i - 1][0]),
                poly[i - 1][1] + t * (poly[i][1] - poly[i - 1][1]),
            ]
        })
        .collect()
}

/// Length of a polyline.
pub fn length(poly: &[P2]) -> f64 {
    poly.windows(2).map(|w| norm(sub(w[1], w[0]))).sum()
}
