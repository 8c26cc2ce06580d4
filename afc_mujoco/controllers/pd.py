"""PD joint control, the paper's baseline (eq. 6).

τ = Kp (θd − θ) + Kd (θ̇d − θ̇), Kp [N m/rad], Kd [N m s/rad]; current I = τ / Kt.
The paper's gains (Kp = 700, Kd = 2.5) are the defaults: a stiff, lightly damped joint servo.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import CONTROLLERS, CompiledForm, ControllerContext, LawController
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class PDGains(Parameters):
    """Paper eq. 6: τ = Kp (θd − θ) + Kd (θ̇d − θ̇)."""

    part = "pd"
    kp: float = param(700.0, unit="N m/rad", low=0.0, low_open=True, help="PD position gain Kp")
    kd: float = param(2.5, unit="N m s/rad", low=0.0, low_open=True, help="PD velocity gain Kd")


@law
def pd_torque(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, kp: np.ndarray,
              kd: np.ndarray, out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """τ (n, joints) [N m] into out: Kp (θd − θ) + Kd (θ̇d − θ̇)."""
    np.subtract(q_ref, q, out)
    np.multiply(out, kp, out)
    np.subtract(qd_ref, qd, scratch)
    np.multiply(scratch, kd, scratch)
    np.add(out, scratch, out)
    return out


@law
def pd_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, torque: np.ndarray, q_ref: np.ndarray,
                qd_ref: np.ndarray, qdd_ref: np.ndarray, kp: np.ndarray, kd: np.ndarray, kt: np.ndarray,
                current: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """I = τ / Kt (n, joints) [A]."""
    pd_torque(q, qd, q_ref, qd_ref, kp, kd, current, scratch)
    np.divide(current, kt, current)
    return current


@CONTROLLERS.register
class PDController(LawController):
    """PD joint control of a set of arms (per-arm gains)."""

    name = "pd"
    label = "PD"
    color = (214, 39, 40)  # red
    parameters = PDGains

    def __init__(self, params: Sequence[PDGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.kp, self.kd, self.kt = self.per_joint("kp"), self.per_joint("kd"), context.kt  # (n, joints)
        self.current = np.zeros_like(self.kp)
        self.scratch = np.zeros_like(self.kp)
        self.form = CompiledForm(pd_currents, (self.kp, self.kd, self.kt, self.current, self.scratch))
