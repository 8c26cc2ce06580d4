"""The disturbance seam: a disturbance is its parameters plus how MuJoCo applies it, hidden from controllers.

A disturbance kind is one module with a frozen `Disturbance` dataclass registered in
`DISTURBANCES`. It may act at three places, each optional:

- `edit_arm(spec)`: on the arm's MjSpec before the batch is compiled (a tendon spring, joint
  friction): MuJoCo then applies it inside every integrator stage;
- an `Applier`: on the batch's MjData/MjModel, once at the start and/or before every step
  (`qfrc_applied`, `xfrc_applied`, a mass that changes during the run);
- `joint_torque(...)`: the torque it produces at the joints, Td, for recordings and tests.

Controllers never see any of it: they see only the arm's sensors (see `controllers.base`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar, Self

import mujoco
import numpy as np

from afc_mujoco.arms.kinematics import ArmKinematics
from afc_mujoco.arms.model import BatchModel
from afc_mujoco.arms.path import Path
from afc_mujoco.errors import ArmFitError, PartError
from afc_mujoco.parameters import Parameters
from afc_mujoco.registry import Registry


class Disturbance(Parameters):
    """Base of every disturbance (a frozen dataclass of its parameters).

    Class attributes: name (registry key and results name, e.g. "torque"), label (titles),
    controller_sees (what a controller can and cannot observe of it, for the README and docs),
    applier (the Applier class that acts on a running batch, or None).
    """

    name: ClassVar[str]
    label: ClassVar[str]
    controller_sees: ClassVar[str]
    applier: ClassVar[type[Applier] | None] = None

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            cls.part = cls.name

    def for_arm(self, n_joints: int, path: Path) -> Self:
        """This disturbance made concrete for an arm of n_joints joints following path (default: as it is):
        one number given for a per-joint vector becomes every joint's; a PartError if it cannot fit."""
        return self

    def edit_arm(self, arm: mujoco.MjSpec) -> None:
        """Change one arm's MjSpec before compiling (default: nothing)."""

    def joint_torque(self, kinematics: ArmKinematics, q: np.ndarray, qd: np.ndarray,
                     time_s: np.ndarray) -> np.ndarray | None:
        """Td (T, joints) [N m] at angles q, velocities qd (T, joints) and instants time_s (T,); None if
        it cannot be told from the state alone."""
        return None


class Applier:
    """Acts on the arms of a running batch that have one kind of disturbance.

    per_arm[i] is arm i's disturbance of this kind, or None. `per_step` says whether before_step
    must be called, `forces_only` what it may change.
    """

    per_step: ClassVar[bool] = False
    # Whether before_step writes only applied forces (qfrc_applied, xfrc_applied), which MuJoCo reads after
    # a step's position and velocity stages: the compiled loop may then compute those before it runs.
    forces_only: ClassVar[bool] = False

    def __init__(self, per_arm: list[Disturbance | None], batch: BatchModel, data: mujoco.MjData) -> None:
        self.per_arm = per_arm
        self.batch = batch
        self.data = data
        self.has = np.array([d is not None for d in per_arm])  # (n,)

    def start(self) -> None:
        """Before the first step (default: nothing)."""

    def before_step(self, k: int, t: float) -> None:
        """Before step k, at time t [s] (only called when per_step)."""

    def compiled(self) -> tuple[Callable[..., None], tuple[object, ...]] | None:
        """before_step as a law and its arguments, law(k, t, *arguments), for the compiled loop (default None:
        a batch with this applier takes the numpy path). Only asked of per-step appliers."""
        return None

    @classmethod
    def has_compiled_form(cls) -> bool:
        """Whether the compiled loop may run this class: it acts only at the start, or defines `compiled` (which may
        still return None for a batch it cannot run compiled)."""
        return not cls.per_step or cls.compiled is not Applier.compiled

    def freeze(self, arms: np.ndarray) -> None:
        """Stop acting on the arms (n,) bool: they diverged and are held at rest."""


DISTURBANCES: Registry[Disturbance] = Registry("disturbance", "afc_mujoco.disturbances", lambda: Disturbance,
                                                required=("label", "controller_sees"))


class DisturbanceSet:
    """The appliers of every disturbance kind present in a batch (arms without a kind are untouched)."""

    def __init__(self, per_arm: list[tuple[Disturbance, ...]], batch: BatchModel, data: mujoco.MjData) -> None:
        self.appliers: list[Applier] = []
        for kind in DISTURBANCES:
            if kind.applier is None:
                continue
            of_kind: list[Disturbance | None] = [next((d for d in ds if isinstance(d, kind)), None) for ds in per_arm]
            if any(d is not None for d in of_kind):
                self.appliers.append(kind.applier(of_kind, batch, data))
        self.per_step = [a for a in self.appliers if a.per_step]

    def start(self) -> None:
        """Before the first step."""
        for applier in self.appliers:
            applier.start()

    def freeze(self, arms: np.ndarray) -> None:
        """Stop every disturbance on the arms (n,) bool."""
        for applier in self.appliers:
            applier.freeze(arms)


def per_joint(values: tuple[float, ...], n_joints: int, where: str) -> tuple[float, ...]:
    """A per-joint vector for n_joints joints: one number is every joint's; PartError unless 1 or n_joints."""
    if len(values) == 1:
        return values * n_joints
    if len(values) != n_joints:
        raise ArmFitError(f"{where} needs 1 or {n_joints} numbers (one per joint of the arm), got {len(values)}")
    return values


def in_space(values: tuple[float, ...], where: str) -> tuple[float, ...]:
    """A world vector (x, y, z): two numbers are (x, y, 0)."""
    if len(values) == 2:
        return (*values, 0.0)
    if len(values) != 3:
        raise PartError(f"{where} needs 2 or 3 numbers (x, y[, z]), got {len(values)}")
    return values


def joint_torque(disturbances: tuple[Disturbance, ...], kinematics: ArmKinematics, q: np.ndarray,
                 qd: np.ndarray, time_s: np.ndarray) -> np.ndarray | None:
    """Td (T, joints) [N m] of a scenario's disturbances acting together; None if one of them cannot tell."""
    total = np.zeros(q.shape)
    for disturbance in disturbances:
        torque = disturbance.joint_torque(kinematics, q, qd, time_s)
        if torque is None:
            return None
        total = total + torque
    return total
