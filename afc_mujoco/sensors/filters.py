"""Discrete filters of the measurement chain, vectorised over the arms of a batch (one row per arm).

Each is a law on arrays with its state in preallocated buffers: no Python objects per step.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from afc_mujoco.kernel.law import law


def lowpass_gain(cutoff_hz: np.ndarray, period_s: float) -> np.ndarray:
    """α = 1 − exp(−2π f_c T) of a first-order section y ← y + α (x − y) (exact for a held input)."""
    return -np.expm1(-2.0 * math.pi * cutoff_hz * period_s)


class LowpassCascade:
    """`order` first-order sections in series, per arm (n, joints); arms of lower order pass through."""

    def __init__(self, gains: np.ndarray, orders: np.ndarray, n_joints: int) -> None:
        """gains: (n,) α of each arm; orders: (n,) number of sections of each arm (0: none)."""
        depth = int(orders.max(initial=0))
        self.alpha = np.ones((depth, len(gains), 1))  # (sections, n, 1)
        self.bypass = np.ones((depth, len(gains), n_joints), dtype=bool)  # arms without this section: input kept
        for section in range(depth):
            self.alpha[section, orders > section, 0] = gains[orders > section]
            self.bypass[section, orders > section] = False
        self.state = np.zeros((depth, len(gains), n_joints))
        self.scratch = np.zeros((len(gains), n_joints))
        self.arguments = (self.alpha, self.bypass, self.state, self.scratch)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample x (n, joints) in place and return it."""
        return lowpass_cascade(x, self.arguments)


@law
def lowpass_cascade(x: np.ndarray, sections: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """x (n, joints) through the sections y ← y + α (x − y) in turn, in place; where a section is bypassed the
    output is exactly x (y + (x − y) may differ from x by a rounding). sections: `LowpassCascade.arguments`."""
    alpha, bypass, state, scratch = sections
    for section in range(state.shape[0]):
        y = state[section]
        np.subtract(x, y, scratch)
        np.multiply(scratch, alpha[section], scratch)
        np.add(y, scratch, y)
        y[:, :] = np.where(bypass[section], x, y)
        x[:, :] = y
    return x


def observer_gains(bandwidth_hz: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(α, β, γ) of the critically damped α-β-γ filter (fading memory θ = exp(−2π f T)), each (n,).

    α = 1 − θ³, β = 1.5 (1 − θ)² (1 + θ), γ = 0.5 (1 − θ)³ (Brookner, *Tracking and Kalman
    Filtering Made Easy*, 1998, ch. 1: the critically damped g-h-k filter).
    """
    theta = np.exp(-2.0 * math.pi * bandwidth_hz * period_s)
    return 1.0 - theta**3, 1.5 * (1.0 - theta) ** 2 * (1.0 + theta), 0.5 * (1.0 - theta) ** 3


class AlphaBetaGamma:
    """The α-β-γ observer on a measured angle: estimates of angle, velocity and acceleration (n, joints)."""

    def __init__(self, bandwidth_hz: np.ndarray, period_s: float, q0: np.ndarray, qd0: np.ndarray) -> None:
        alpha, beta, gamma = observer_gains(bandwidth_hz, period_s)
        self.alpha, self.beta, self.gamma = alpha[:, None], (beta / period_s)[:, None], (2.0 * gamma / period_s**2)[:, None]
        self.period = period_s
        self.q, self.qd, self.qdd = q0.copy(), qd0.copy(), np.zeros_like(q0)
        self.residual = np.zeros_like(q0)

    def __call__(self, z: np.ndarray) -> None:
        """Update with the measured angle z (n, joints) [rad]: predict over one period, then correct."""
        alpha_beta_gamma(z, self.arguments)

    @property
    def arguments(self) -> tuple[Any, ...]:
        """What `alpha_beta_gamma` takes after z: (t [s], α, β, γ, q, q̇, q̈, residual)."""
        return self.period, self.alpha, self.beta, self.gamma, self.q, self.qd, self.qdd, self.residual


@law
def alpha_beta_gamma(z: np.ndarray, observer: tuple[Any, ...]) -> None:
    """One update of the α-β-γ observer (its q, qd, qdd (n, joints) in place) with the measured angle z;
    observer: `AlphaBetaGamma.arguments` (t [s] first)."""
    t, alpha, beta, gamma, q, qd, qdd, residual = observer
    np.add(q, t * qd + 0.5 * t * t * qdd, q)
    np.add(qd, t * qdd, qd)
    np.subtract(z, q, residual)
    np.add(q, alpha * residual, q)
    np.add(qd, beta * residual, qd)
    np.add(qdd, gamma * residual, qdd)
