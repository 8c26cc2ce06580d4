"""Active Force Control (paper eqs. 3-5; Hewit & Burdess 1981, Mailah, Hewit & Meeran).

θ̈ref = Kp e + Kd ė (+ θ̈d with feed-forward)              outer loop [rad/s^2]
Ic = IN θ̈ref / Kt                                        command current [A]
Td* = Tq − IN θ̈                                          from the *measured* torque and acceleration [N m]
Ia = Kc Td* / Kt,   I = Ic + Ia                           AFC current [A]

IN = c·diag(H(q)) [kg m^2] with H from MuJoCo at the measured angles (`DynamicsModel`). Td* of
instant k uses the torque and acceleration measured over step k−1: a one-step loop whose
stability limits c (see `sim/analysis.py`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import (
    CONTROLLERS,
    CompiledForm,
    ControllerContext,
    model_param,
)
from afc_mujoco.controllers.dynamics import Dynamics, inertia_diagonal
from afc_mujoco.controllers.outer_loop import (
    OuterLoop,
    OuterLoopController,
    kd_param,
    kp_param,
    outer_loop_acceleration,
)
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters, param


def c_param(default: float) -> float:
    """The inertia-estimate factor c of IN = c·diag(H)."""
    return param(default, unit="-", low=0.0, low_open=True, help="inertia-estimate factor: IN = c·diag(H)")


def feedforward_param() -> bool:
    """Whether the outer loop adds the path's joint acceleration."""
    return param(False, help="add the path's joint acceleration θ̈d to θ̈ref")


@dataclass(frozen=True, kw_only=True)
class AFCGains(Parameters):
    """Paper eqs. 3-5; c = 0.8 is this project's choice inside the paper's 0.4 < c < 1.2 (see README)."""

    part = "afc"
    kp: float = kp_param()
    kd: float = kd_param()
    c: float = c_param(0.8)
    kc: float = param(1.0, unit="-", low=0.0, low_open=True, help="AFC constant Kc (1 = full AFC)")
    feedforward: bool = feedforward_param()
    model: str = model_param()


@law
def afc_current(qdd_ref: np.ndarray, qdd: np.ndarray, torque: np.ndarray, diag_h: np.ndarray, c: np.ndarray,
                kc: np.ndarray, kt: np.ndarray, inertia: np.ndarray, estimate: np.ndarray, current: np.ndarray,
                scratch: np.ndarray) -> np.ndarray:
    """AFC's current (n, joints) [A] into current; IN into inertia and Td* into estimate (each (n, joints))."""
    np.multiply(diag_h, c, inertia)
    np.multiply(inertia, qdd, scratch)
    np.subtract(torque, scratch, estimate)
    np.multiply(inertia, qdd_ref, current)
    np.multiply(kc, estimate, scratch)
    np.add(current, scratch, current)
    np.divide(current, kt, current)
    return current


@law
def afc_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, torque: np.ndarray, q_ref: np.ndarray,
                 qd_ref: np.ndarray, qdd_ref: np.ndarray, outer: OuterLoop, dynamics: Dynamics,
                 c: np.ndarray, kc: np.ndarray, kt: np.ndarray, inertia: np.ndarray, estimate: np.ndarray,
                 current: np.ndarray) -> np.ndarray:
    """AFC's currents (n, joints) [A] at one instant: the outer loop, IN = c·diag(H(q)), then `afc_current`."""
    qdd_ref_out = outer_loop_acceleration(q, qd, q_ref, qd_ref, qdd_ref, outer)
    return afc_current(qdd_ref_out, qdd, torque, inertia_diagonal(dynamics, q), c, kc, kt, inertia, estimate,
                       current, outer.scratch)


@CONTROLLERS.register
class AFCController(OuterLoopController):
    """Active Force Control of a set of arms (per-arm gains)."""

    name = "afc"
    label = "AFC"
    color = (31, 119, 180)  # blue
    parameters = AFCGains
    signals_exposed = ("disturbance_estimate_nm", "inertia_estimate_kgm2")

    def __init__(self, params: Sequence[AFCGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.c, self.kc = self.per_joint("c"), self.per_joint("kc")
        self.form = CompiledForm(afc_currents, (
            self.outer_loop, self.dynamics.handle, self.c, self.kc, self.kt, self.signals["inertia_estimate_kgm2"],
            self.signals["disturbance_estimate_nm"], self.current))
