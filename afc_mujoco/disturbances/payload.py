"""A payload change during the run: the arm picks up extra mass at its end point.

Not in the paper. Default: +0.5 kg (five times the paper's 0.1 kg payload) at t = 5 s, halfway
through the paper's 10 s run. The simulated arm's mass changes in its MjModel; a controller whose
model is "plant" computes H from that same model (it is told), one whose model is "nominal"
keeps the MJCF's payload (it is not told: the change is a disturbance it must reject).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from afc_mujoco.arms.model import BatchModel
from afc_mujoco.disturbances.base import DISTURBANCES, Applier, Disturbance
from afc_mujoco.parameters import param

MAX_EXTRA_MASS_KG = 1e3


@DISTURBANCES.register
@dataclass(frozen=True, kw_only=True)
class PayloadChange(Disturbance):
    """Extra point mass Δm [kg] added to the payload body at time t_c [s] (from the step nearest t_c on)."""

    name = "payload"
    label = "payload change"
    controller_sees = ("with model = nominal, nothing (its H keeps the MJCF's payload); with model = plant, "
                       "the new mass in H (an oracle)")
    mass_kg: float = param(0.5, unit="kg", low=0.0, high=MAX_EXTRA_MASS_KG, help="mass added to the payload Δm")
    time_s: float = param(5.0, unit="s", low=0.0, help="when the mass is added t_c")


class _PayloadApplier(Applier):
    """Adds the mass at the chosen step, then recomputes MuJoCo's mass-derived constants (`mj_setConst`)."""

    per_step = True

    def __init__(self, per_arm: list[Disturbance | None], batch: BatchModel, data: mujoco.MjData) -> None:
        super().__init__(per_arm, batch, data)
        h = batch.model.opt.timestep
        self.changes: dict[int, list[tuple[int, float]]] = {}  # step -> [(arm, Δm)]
        for arm, d in enumerate(per_arm):
            if isinstance(d, PayloadChange):
                self.changes.setdefault(int(round(d.time_s / h)), []).append((arm, d.mass_kg))
        self.frozen = np.zeros(len(per_arm), dtype=bool)

    def before_step(self, k: int, t: float) -> None:
        changes = self.changes.get(k)
        if changes is None:
            return
        model = self.batch.model
        for arm, mass in changes:
            if not self.frozen[arm]:
                model.body_mass[self.batch.payload_body[arm]] += mass
        mujoco.mj_setConst(model, mujoco.MjData(model))  # subtree masses etc.; a scratch MjData keeps the state

    def freeze(self, arms: np.ndarray) -> None:
        self.frozen |= arms


PayloadChange.applier = _PayloadApplier
