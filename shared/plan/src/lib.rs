//! Flatness-based motion planning: rest-to-rest, via-point, time-optimal, baselines.
