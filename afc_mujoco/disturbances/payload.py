"""A payload change during the run: the arm picks up extra mass at its end point.

Not in the paper. Default: +0.5 kg (five times the paper's 0.1 kg payload) at t = 5 s, halfway
through the paper's 10 s run. The simulated arm's mass changes in its MjModel; a controller whose
model is "plant" computes H from that same model (it is told), one whose model is "nominal"
keeps the MJCF's payload (it is not told: the change is a disturbance it must reject).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from afc_mujoco.arms.model import BatchModel
from afc_mujoco.disturbances.base import DISTURBANCES, Applier, Disturbance
from afc_mujoco.kernel.law import law
from afc_mujoco.kernel.mujoco_c import mj_setConst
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
        changes = sorted((int(round(d.time_s / h)), arm, d.mass_kg) for arm, d in enumerate(per_arm)
                         if isinstance(d, PayloadChange))
        self.steps = np.array([step for step, _, _ in changes], dtype=np.int64)  # when [step]
        self.arms = np.array([arm for _, arm, _ in changes], dtype=np.int64)  # which arm
        self.masses = np.array([mass for _, _, mass in changes])  # Δm [kg]
        self.frozen = np.zeros(len(per_arm), dtype=bool)
        self.scratch = mujoco.MjData(batch.model)  # mj_setConst's workspace: the batch's state stays as it is
        self.arguments = (self.steps, self.arms, self.masses, self.frozen, batch.model.body_mass,
                          batch.payload_body, batch.model._address, self.scratch._address)
        self.change_steps = set(self.steps.tolist())

    def before_step(self, k: int, t: float) -> None:
        if k in self.change_steps:
            payload_change(k, t, *self.arguments)

    def compiled(self) -> tuple[Callable[..., None], tuple[object, ...]]:
        return payload_change, self.arguments

    def freeze(self, arms: np.ndarray) -> None:
        self.frozen |= arms


@law
def payload_change(k: int, t: float, steps: np.ndarray, arms: np.ndarray, masses: np.ndarray, frozen: np.ndarray,
                   body_mass: np.ndarray, payload_body: np.ndarray, model: int, scratch: int) -> None:
    """At a step k of `steps`: the payload of each of its arms not frozen gains its mass, then `mj_setConst`."""
    changed = False
    for i in range(steps.size):
        if steps[i] == k:
            changed = True
            if not frozen[arms[i]]:
                body_mass[payload_body[arms[i]]] += masses[i]
    if changed:
        mj_setConst(model, scratch)


PayloadChange.applier = _PayloadApplier
