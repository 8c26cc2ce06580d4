"""Harmonic joint torque: the paper's "15 sin(5t)" read as a torque on each joint, not a tip force.

Not the paper's reading (its text says "horizontal harmonic force ... at the end of link 2", which
`harmonic` implements); a hypothesis about its setup that `benchmarks/paper_hypotheses.py` tests.
Defaults: A = 15 N m on both joints (the paper's 15, on the joints its constant torque acts on)
at ω = 5 rad/s.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from afc_mujoco.arms.kinematics import ArmKinematics
from afc_mujoco.arms.model import BatchModel
from afc_mujoco.arms.path import Path
from afc_mujoco.disturbances.base import DISTURBANCES, Applier, Disturbance, per_joint
from afc_mujoco.disturbances.torque import MAX_DISTURBANCE_TORQUE_NM
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import param


@DISTURBANCES.register
@dataclass(frozen=True, kw_only=True)
class HarmonicTorque(Disturbance):
    """Torque A sin(ω t) [N m] on each joint, through `qfrc_applied`, held over each step."""

    name = "harmonic_torque"
    label = "harmonic joint torque"
    controller_sees = "nothing directly; the torque sensor reads only the motor's torque, the acceleration shows the sum"
    amplitude_nm: tuple[float, ...] = param((15.0,), unit="N m", low=-MAX_DISTURBANCE_TORQUE_NM,
                                            high=MAX_DISTURBANCE_TORQUE_NM,
                                            help="harmonic joint-torque amplitude A on each joint in A sin(ω t) "
                                                 "(one number: every joint)")
    frequency_rad_s: float = param(5.0, unit="rad/s", low=0.0, help="harmonic joint-torque frequency ω")

    def for_arm(self, n_joints: int, path: Path) -> HarmonicTorque:
        """One amplitude per joint."""
        return dataclasses.replace(self, amplitude_nm=per_joint(self.amplitude_nm, n_joints,
                                                                "harmonic_torque.amplitude_nm"))

    def torque(self, time_s: np.ndarray) -> np.ndarray:
        """The torque (T, joints) [N m] at instants time_s (T,)."""
        return np.asarray(self.amplitude_nm) * np.sin(self.frequency_rad_s * time_s)[:, None]

    def joint_torque(self, kinematics: ArmKinematics, q: np.ndarray, qd: np.ndarray,
                     time_s: np.ndarray) -> np.ndarray:
        """A sin(ω t), whatever the pose."""
        return np.broadcast_to(self.torque(time_s), q.shape)


class _HarmonicTorqueApplier(Applier):
    """Writes base + A sin(ω t) into `qfrc_applied` before each step.

    base is what `qfrc_applied` holds when the first step begins, after every applier's `start`
    (the constant torque's 10 N m, or zero), so that both kinds can act on one arm together.
    """

    per_step = True
    forces_only = True

    def __init__(self, per_arm: list[Disturbance | None], batch: BatchModel, data: mujoco.MjData) -> None:
        super().__init__(per_arm, batch, data)
        n = len(per_arm)
        self.amplitude = np.zeros((n, batch.n_joints))  # [N m]
        self.frequency = np.zeros((n, 1))  # [rad/s]
        for arm, d in enumerate(per_arm):
            if isinstance(d, HarmonicTorque):
                self.amplitude[arm] = d.amplitude_nm
                self.frequency[arm] = d.frequency_rad_s
        self.target = batch.reshape(data.qfrc_applied)  # (n, joints) view
        self.base = np.zeros((n, batch.n_joints))  # [N m], read at the first step
        self.based = np.zeros(1, dtype=bool)  # whether base has been read
        self.phase = np.empty((n, 1))
        self.added = np.empty((n, batch.n_joints))

    def before_step(self, k: int, t: float) -> None:
        harmonic_torque(k, t, *self.arguments)

    @property
    def arguments(self) -> tuple[np.ndarray, ...]:
        return self.frequency, self.amplitude, self.base, self.based, self.phase, self.added, self.target

    def compiled(self) -> tuple[Callable[..., None], tuple[object, ...]]:
        return harmonic_torque, self.arguments

    def freeze(self, arms: np.ndarray) -> None:
        self.amplitude[arms] = 0.0
        self.base[arms] = 0.0  # (before the first step, base is read after this, from the zeroed target)
        self.target[arms] = 0.0


@law
def harmonic_torque(k: int, t: float, frequency: np.ndarray, amplitude: np.ndarray, base: np.ndarray,
                    based: np.ndarray, phase: np.ndarray, added: np.ndarray, target: np.ndarray) -> None:
    """base + A sin(ω t) (n, joints) [N m] into target; base is target as the first call finds it."""
    if not based[0]:
        base[:, :] = target
        based[0] = True
    np.multiply(frequency, t, phase)
    np.sin(phase, phase)
    np.multiply(amplitude, phase, added)
    np.add(base, added, target)


HarmonicTorque.applier = _HarmonicTorqueApplier
