"""Test helpers: a controller built outside the simulation loop, on a batch model of its own."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from afc_mujoco.arms.model import BatchModel
from afc_mujoco.arms.path import JointReference
from afc_mujoco.controllers import Controller, ControllerContext
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.parameters import Parameters


def controller_for(cls: type[Controller], params: Sequence[Parameters], batch: BatchModel,
                   reference: JointReference | None = None, nominal: BatchModel | None = None) -> Controller:
    """cls driving every arm of batch ("plant" dynamics: batch; "nominal": nominal, or batch)."""
    n = batch.n_arms
    if reference is None:
        zeros = np.zeros((1, batch.n_joints))
        reference = JointReference(time_s=np.zeros(1), q=zeros, qd=zeros, qdd=zeros, end_point=zeros)
    models = {"plant": batch, "nominal": nominal or batch}
    context = ControllerContext(n_arms=n, n_joints=batch.n_joints, timestep_s=batch.model.opt.timestep,
                                kt=batch.motor_gear, reference=reference,
                                dynamics=lambda source: DynamicsModel(models[source], slice(0, n)))
    return cls(params, context)
