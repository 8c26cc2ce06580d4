"""A user's controller, outside the afc-mujoco package: PD with each joint critically damped."""

from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers import Controller, Measurement, ReferenceSample
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class CriticalPDGains(Parameters):
    part = "critical_pd"
    kp: float = param(700.0, unit="N m/rad", low=0.0, low_open=True, help="position gain Kp")


class CriticalPD(Controller):
    """τ = Kp e + Kd ė with Kd = 2 √(Kp H_ii), H_ii of the nominal arm at the path's start."""

    name, label, color = "critical_pd", "critical PD", (23, 190, 207)
    parameters = CriticalPDGains

    def __init__(self, params, context):
        super().__init__(params, context)
        start = np.broadcast_to(context.reference.q[0], (context.n_arms, context.n_joints))
        inertia = context.dynamics("nominal").inertia_diagonal(start)  # [kg m^2], (arms, joints)
        self.kp = self.per_joint("kp")
        self.kd = 2.0 * np.sqrt(self.kp * inertia)
        self.kt = context.kt

    def currents(self, m: Measurement, ref: ReferenceSample) -> np.ndarray:
        torque = self.kp * (ref.q - m.q) + self.kd * (ref.qd - m.qd)  # [N m]
        return torque / self.kt  # motor currents [A]
