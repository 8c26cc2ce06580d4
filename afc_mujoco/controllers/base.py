"""Controllers: PD and Active Force Control, vectorised over the arms of a batch.

A controller sees only what a real arm offers: the measured joint angles, velocities and
accelerations, the measured joint torque (the joint-torque sensor), the time and the reference.
It returns motor currents [A]; the motor makes the joint torque Kt·I. It never sees the
disturbance. Arrays are (n, 2): one row per arm this controller drives, one column per joint.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """What the arm's sensors give at one control instant, each (n, 2).

    q [rad], qd [rad/s]; qdd [rad/s^2] and torque [N m] describe the step that just ended
    (acceleration as Δq̇/h over it, torque as the torque sensor read during it); both are zero
    before the first step. The arrays may be views of the simulation's buffers, valid only during
    the controller call that receives them: a controller that keeps a measurement copies it.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The desired joint motion at one instant, each (2,): q [rad], qd [rad/s], qdd [rad/s^2]."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


class InertiaDiagonal(Protocol):
    """Gives the diagonal of the controller's inertia matrix H(q) [kg m^2] at measured angles."""

    def __call__(self, q: np.ndarray, arms: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, kw_only=True)
class PDGains:
    """Paper eq. 6: τ = Kp (θd − θ) + Kd (θ̇d − θ̇); Kp [N m/rad], Kd [N m s/rad]."""

    kp: float = 700.0
    kd: float = 2.5


@dataclass(frozen=True, kw_only=True)
class AFCGains:
    """Paper eqs. 3-5.

    kp [s^-2], kd [s^-1]: outer loop making θ̈ref = Kp e + Kd ė (+ θ̈d when feedforward).
    c [-]: inertia estimate IN = c·diag(H). kc [-]: AFC constant (1 = full AFC).
    inertia_model: whose H the estimate uses: "plant", the simulated arm itself (the paper's
    assumption), or "nominal", the arm as the MJCF file describes it, so that a payload the
    controller was not told about (Scenario.payload_mass_kg) goes into the disturbance.
    """

    kp: float = 750.0
    kd: float = 500.0
    c: float = 0.8
    kc: float = 1.0
    feedforward: bool = False
    inertia_model: str = "plant"


INERTIA_MODELS = ("plant", "nominal")


class PDController:
    """PD joint control of a set of arms (per-arm gains)."""

    def __init__(self, gains: list[PDGains], kt: np.ndarray) -> None:
        # Gains are stored (n, 2), one column per joint: no broadcasting in the per-step arithmetic.
        self.kp = np.array([[g.kp, g.kp] for g in gains])  # (n, 2)
        self.kd = np.array([[g.kd, g.kd] for g in gains])  # (n, 2)
        self.kt = kt  # (n, 2) [N m/A]

    def currents(self, m: Measurement, ref: ReferenceSample, arms: np.ndarray) -> np.ndarray:
        """Motor currents (n, 2) [A] = τ / Kt."""
        torque = ref.q - m.q
        torque *= self.kp
        rate_term = ref.qd - m.qd
        rate_term *= self.kd
        torque += rate_term
        torque /= self.kt
        return torque


@dataclass(frozen=True)
class AFCTerms:
    """AFC's internal signals of one control instant, each (n, 2).

    inertia [kg m^2] = IN (the diagonal estimate), disturbance_estimate [N m] = Td*,
    current [A] = Ic + Ia.
    """

    inertia: np.ndarray
    disturbance_estimate: np.ndarray
    current: np.ndarray


class AFCController:
    """Active Force Control of a set of arms (per-arm gains)."""

    def __init__(self, gains: list[AFCGains], kt: np.ndarray, inertia_diagonal: InertiaDiagonal) -> None:
        # Gains are stored (n, 2), one column per joint: no broadcasting in the per-step arithmetic.
        self.kp = np.array([[g.kp, g.kp] for g in gains])
        self.kd = np.array([[g.kd, g.kd] for g in gains])
        self.c = np.array([[g.c, g.c] for g in gains])
        self.kc = np.array([[g.kc, g.kc] for g in gains])
        self.feedforward = np.array([[1.0, 1.0] if g.feedforward else [0.0, 0.0] for g in gains])
        self.any_feedforward = any(g.feedforward for g in gains)
        self.kt = kt
        self.inertia_diagonal = inertia_diagonal

    def terms(self, m: Measurement, ref: ReferenceSample, arms: np.ndarray) -> AFCTerms:
        """Ic = IN θ̈ref / Kt; Td* = Tq − IN θ̈ (measured); Ia = Kc Td* / Kt; I = Ic + Ia."""
        # In-place steps in the order of the formulas (a few numpy calls per step; same numbers).
        qdd_ref = ref.q - m.q
        qdd_ref *= self.kp
        scratch = ref.qd - m.qd
        scratch *= self.kd
        qdd_ref += scratch
        if self.any_feedforward:
            np.multiply(self.feedforward, ref.qdd, out=scratch)
            qdd_ref += scratch
        inertia = self.inertia_diagonal(m.q, arms) * self.c
        np.multiply(inertia, m.qdd, out=scratch)
        disturbance_estimate = m.torque - scratch
        current = inertia * qdd_ref
        np.multiply(self.kc, disturbance_estimate, out=scratch)
        current += scratch
        current /= self.kt
        return AFCTerms(inertia, disturbance_estimate, current)

    def currents(self, m: Measurement, ref: ReferenceSample, arms: np.ndarray) -> np.ndarray:
        """Motor currents (n, 2) [A]."""
        return self.terms(m, ref, arms).current
