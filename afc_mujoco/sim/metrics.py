"""Track-error metrics and the stability verdict.

Track error e_k = |p_desired(t_k) − p_actual(t_k)| [m], the end point's Euclidean distance from
where the path wants it, both at the same instant t_k = k·h, sampled after every step
k = 1 … n_steps. mean (the paper's "mean track error"), RMS and maximum are over those samples.

Stability rule: a scenario is unstable (diverged) at the first step where any of these holds;
it is then stopped and reports no error metrics.
- the state or the motor current is not finite;
- a joint speed exceeds MAX_JOINT_SPEED_RAD_S (the path itself needs under 1.5 rad/s);
- a motor current exceeds MAX_CURRENT_A (a guard that keeps the numbers MuJoCo sees finite);
- the end point is more than MAX_TRACK_ERROR_M (half the circle's radius) off the path: the arm
  no longer follows it. An AFC whose inertia estimate is too large (c above about 0.95 at 1 ms here)
  chatters in bursts wherever the arm's pose makes its one-step-delayed loop unstable; the bursts
  throw the end point centimetres off the path before the pose changes and they die down, so this
  rule, not the speed rule, is what catches them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_JOINT_SPEED_RAD_S = 20.0
MAX_CURRENT_A = 10_000.0
MAX_TRACK_ERROR_M = 0.05


@dataclass(frozen=True)
class TrackingMetrics:
    """mean, RMS and maximum track error [m]."""

    mean_error_m: float
    rms_error_m: float
    max_error_m: float


def diverged_state(qd: np.ndarray, q: np.ndarray, error_m: np.ndarray) -> np.ndarray:
    """(n,) True where an arm's state (q, qd: (n, 2)) or track error (n,) breaks the rule."""
    finite = np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1)
    # NaN compares False, so non-finite rows are caught by `finite` alone.
    return ~finite | (np.abs(qd).max(axis=1) > MAX_JOINT_SPEED_RAD_S) | (error_m > MAX_TRACK_ERROR_M)


def diverged_current(current_a: np.ndarray) -> np.ndarray:
    """(n,) True where a motor current (n, 2) [A] is not finite or above MAX_CURRENT_A."""
    return ~np.isfinite(current_a).all(axis=1) | (np.abs(current_a).max(axis=1) > MAX_CURRENT_A)


class ErrorAccumulator:
    """Running sum, sum of squares and maximum of the track error of n arms."""

    def __init__(self, n: int) -> None:
        self.total = np.zeros(n)
        self.total_sq = np.zeros(n)
        self.maximum = np.zeros(n)
        self.count = 0

    def add(self, error_m: np.ndarray) -> None:
        """Add one sample (n,) [m] per arm."""
        self.total += error_m
        self.total_sq += error_m * error_m
        np.maximum(self.maximum, error_m, out=self.maximum)
        self.count += 1

    def metrics(self, arm: int) -> TrackingMetrics:
        """Metrics of one arm over the samples added."""
        return TrackingMetrics(
            mean_error_m=float(self.total[arm] / self.count),
            rms_error_m=float(np.sqrt(self.total_sq[arm] / self.count)),
            max_error_m=float(self.maximum[arm]),
        )


def metrics_of_series(error_m: np.ndarray) -> TrackingMetrics:
    """Metrics of a whole error series (k,) [m]."""
    return TrackingMetrics(
        mean_error_m=float(np.mean(error_m)),
        rms_error_m=float(np.sqrt(np.mean(error_m**2))),
        max_error_m=float(np.max(error_m)),
    )
