"""The arm's MJCF model: where it lives, and how a batch of independent arms is compiled from it.

A batch is one MuJoCo model holding N copies of the arm as separate kinematic trees. The trees
share no joint, contact or constraint, so each arm's motion depends on its own inputs only and
one `mj_step` advances every scenario of the batch at once.
"""

from __future__ import annotations

import functools
import importlib.resources
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import mujoco
import numpy as np

ARM_MODEL_FILE = "two_link_arm.xml"
JOINTS = ("shoulder", "elbow")
TORQUE_SENSORS = ("shoulder_torque", "elbow_torque")


def arm_model_path() -> Path:
    """Path of the packaged arm MJCF (installed wheel or source tree)."""
    try:
        path = Path(str(importlib.resources.files("afc_mujoco.models") / ARM_MODEL_FILE))
    except ModuleNotFoundError:
        path = Path(__file__).resolve().parents[2] / "models" / ARM_MODEL_FILE
    if not path.is_file():
        path = Path(__file__).resolve().parents[2] / "models" / ARM_MODEL_FILE
    return path


def load_arm_model() -> mujoco.MjModel:
    """The single arm as written in the MJCF file."""
    return mujoco.MjModel.from_xml_path(str(arm_model_path()))


@functools.cache
def nominal_payload_mass_kg() -> float:
    """The payload mass the MJCF file gives [kg]: what a scenario without its own payload simulates."""
    return float(load_arm_model().body("payload").mass[0])


class ArmEdit(Protocol):
    """Something that changes one arm's MjSpec before the batch is compiled (e.g. a disturbance)."""

    def edit_arm(self, arm: mujoco.MjSpec) -> None: ...


@functools.cache
def nominal_motor_gear() -> np.ndarray:
    """Kt of each joint's motor as the MJCF file gives it (joints,) [N m/A]: what a controller assumes."""
    model = load_arm_model()
    return np.array([model.actuator(joint).gear[0] for joint in JOINTS])


@dataclass(frozen=True, kw_only=True)
class ArmVariant:
    """What may differ between the arms of one batch.

    payload_mass_kg: mass of the point payload at the end point [kg]; None keeps the MJCF value.
    edits: changes to the arm's MjSpec (disturbances that live in the model: springs, friction).
    """

    payload_mass_kg: float | None = None
    edits: tuple[ArmEdit, ...] = ()


@dataclass(frozen=True)
class BatchModel:
    """A compiled batch of N arms with the index arrays that address arm i's pieces.

    Each arm has n_joints hinge dofs, stored contiguously, so `qpos.reshape(N, n_joints)` is arm-major.
    """

    model: mujoco.MjModel
    n_arms: int
    n_joints: int
    dofs: np.ndarray  # (N, joints) dof index of each arm's joints
    spring_tendon: np.ndarray  # (N,) tendon id of each arm's end-point spring
    payload_body: np.ndarray  # (N,) body id of each arm's payload (its centre of mass is the end point)
    tip_site: np.ndarray  # (N,) site id of each arm's end point
    torque_sensor_adr: np.ndarray  # (N, 2) sensordata addresses of the joint-torque sensors
    motor_gear: np.ndarray  # (N, 2) Kt of each motor [N m/A]

    def reshape(self, flat: np.ndarray) -> np.ndarray:
        """View an (N·joints,) dof-ordered array as (N, joints)."""
        return flat.reshape(self.n_arms, self.n_joints)


def build_batch(
    variants: list[ArmVariant], *, timestep_s: float, integrator: mujoco.mjtIntegrator,
    gravity_m_s2: tuple[float, ...] | None = None,
) -> BatchModel:
    """Compile one MuJoCo model holding one arm per variant, prefixed `arm{i}/`.

    gravity_m_s2: the world's gravity (x, y, z) [m/s^2]; None keeps the MJCF's.
    """
    if not variants:
        raise ValueError("a batch needs at least one arm")
    path = str(arm_model_path())
    batch = mujoco.MjSpec.from_file(path)
    # Keep the file's <option> and <default>, drop its single arm: arms are attached below.
    for body in list(batch.worldbody.bodies):
        batch.delete(body)
    for site in list(batch.worldbody.sites):
        batch.delete(site)
    for element in [*batch.tendons, *batch.actuators, *batch.sensors, *batch.keys]:
        batch.delete(element)
    batch.option.timestep = timestep_s
    batch.option.integrator = integrator
    if gravity_m_s2 is not None:
        batch.option.gravity = list(gravity_m_s2)
    for i, variant in enumerate(variants):
        arm = mujoco.MjSpec.from_file(path)
        arm.option.timestep, arm.option.integrator = timestep_s, integrator  # no attach conflict
        arm.option.gravity = batch.option.gravity
        if variant.payload_mass_kg is not None:
            arm.body("payload").mass = variant.payload_mass_kg
        for edit in variant.edits:
            edit.edit_arm(arm)
        for key in list(arm.keys):
            arm.delete(key)
        batch.attach(arm, prefix=f"arm{i}/", frame=batch.worldbody.add_frame())
    model = batch.compile()
    n = len(variants)
    names = [[f"arm{i}/{joint}" for joint in JOINTS] for i in range(n)]
    dof = np.array([[model.joint(j).dofadr[0] for j in row] for row in names])
    if not np.array_equal(dof.ravel(), np.arange(2 * n)):
        raise RuntimeError("arm dofs are not contiguous in arm order")
    return BatchModel(
        model=model,
        n_arms=n,
        n_joints=len(JOINTS),
        dofs=dof,
        spring_tendon=np.array([model.tendon(f"arm{i}/spring").id for i in range(n)]),
        payload_body=np.array([model.body(f"arm{i}/payload").id for i in range(n)]),
        tip_site=np.array([model.site(f"arm{i}/tip").id for i in range(n)]),
        torque_sensor_adr=np.array(
            [[model.sensor(f"arm{i}/{s}").adr[0] for s in TORQUE_SENSORS] for i in range(n)]
        ),
        motor_gear=np.array(
            [[model.actuator(f"arm{i}/{j}").gear[0] for j in JOINTS] for i in range(n)]
        ),
    )
