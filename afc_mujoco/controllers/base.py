"""The controller seam: what every controller is given, what it may see, and what it returns.

A controller drives a group of arms of a batch (one row per arm, one column per joint) with
per-arm parameters. At each control instant it sees only what a real arm offers, the
`Measurement` (joint angles, velocities, the measured acceleration, the joint-torque sensor),
the `ReferenceSample` at that instant, and, if it asks for one, a `DynamicsModel` that MuJoCo
evaluates on the controller's own MjData at the *measured* state, from the plant's model or the
nominal MJCF. It returns motor currents [A] (the motor makes the joint torque Kt·I). It never
sees the disturbance nor the simulated arm's state (H at the measured angles may be read from the
simulated arm's step where those angles are its own, bit for bit: `controllers/dynamics.py`).

To add a controller: one module with a `Parameters` dataclass (see `afc_mujoco.parameters`) and
a `Controller` subclass decorated with `@CONTROLLERS.register`; see `pd.py`, the shortest.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from afc_mujoco.arms.path import JointReference
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.parameters import Parameters, param
from afc_mujoco.registry import Registry

MODEL_SOURCES = ("plant", "nominal")

# Internal signals a controller may expose for recordings, each (n, joints) per control instant.
SIGNALS: dict[str, str] = {
    "disturbance_estimate_nm": "its estimate Td* of the torque to cancel [N m] (it estimates −Td)",
    "inertia_estimate_kgm2": "its diagonal inertia estimate IN [kg m^2]",
}


@dataclass(frozen=True)
class Measurement:
    """What the arm's sensors give at one control instant, each (n, joints).

    q [rad], qd [rad/s]; qdd [rad/s^2] and torque [N m] describe the step that just ended
    (acceleration as Δq̇/h over it, torque as the torque sensor read during it); both are zero
    before the first step. The arrays are views of the simulation's buffers, valid only during
    the controller call that receives them: a controller that keeps a measurement copies it.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    torque: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The desired joint motion at one instant, each (joints,): q [rad], qd [rad/s], qdd [rad/s^2]."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is given when it is built, for the n arms it drives.

    timestep_s: the control period [s]; kt: (n, joints) the torque constant it assumes [N m/A];
    reference: the whole joint reference of the run (for tuning rules); dynamics(source): a
    DynamicsModel of its arms from "plant" (the simulated arm, payload changes included) or
    "nominal" (the arm as the MJCF file describes it), on an MjData of its own.
    """

    n_arms: int
    n_joints: int
    timestep_s: float
    kt: np.ndarray
    reference: JointReference
    dynamics: Callable[[str], DynamicsModel]


class Controller(ABC):
    """Base of every controller.

    Class attributes: name (registry key, e.g. "afc"), label (legends, e.g. "AFC"), color (RGB
    0-255 in recordings and figures), parameters (its Parameters dataclass), signals (names from
    SIGNALS it refreshes in `self.signals` at every call).
    """

    name: ClassVar[str]
    label: ClassVar[str]
    color: ClassVar[tuple[int, int, int]]
    parameters: ClassVar[type[Parameters]]
    signals_exposed: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params: Sequence[Parameters], context: ControllerContext) -> None:
        self.params = list(params)
        self.context = context
        self.signals: dict[str, np.ndarray] = {
            name: np.full((context.n_arms, context.n_joints), np.nan) for name in self.signals_exposed}

    @abstractmethod
    def currents(self, m: Measurement, ref: ReferenceSample) -> np.ndarray:
        """Motor currents (n, joints) [A] for this instant (may be a buffer the controller reuses)."""

    def commanded(self, current: np.ndarray) -> None:
        """The current (n, joints) [A] the drive applies after its limit, when it has one (default: ignored).

        Controllers whose law uses their own last command, or an integrator, override it so that a
        saturated drive does not make them wind up.
        """
        return None

    @classmethod
    def group(cls, params: Parameters) -> Hashable:
        """Arms whose parameters give the same group share one controller object (default: the model source)."""
        return getattr(params, "model", "")

    def per_joint(self, field: str) -> np.ndarray:
        """A scalar parameter of every arm as an (n, joints) array: no broadcasting in per-step arithmetic."""
        return np.array([[float(getattr(p, field))] * self.context.n_joints for p in self.params])

    def compiled(self) -> CompiledForm | None:
        """The form the compiled loop runs (default None: a batch with this controller takes the numpy path)."""
        return None

    @classmethod
    def has_compiled_form(cls) -> bool:
        """Whether the compiled loop can run this class: a `LawController` whose currents and commanded are its
        form's laws (one that overrides them runs on the numpy path)."""
        return (cls.compiled is not Controller.compiled and cls.currents is LawController.currents
                and cls.commanded is LawController.commanded)


@dataclass(frozen=True)
class CompiledForm:
    """A controller as laws (`afc_mujoco.kernel.law`) and the arrays they work on, for both paths.

    currents(q, qd, qdd, torque, q_ref, qd_ref, qdd_ref, *arguments) -> (n, joints) [A]: the
    measurement and the reference sample, then the controller's own arrays (gains, state,
    buffers, a `Dynamics` handle). commanded(current, *commanded_arguments), if not None, hears
    what a saturated drive applied. estimate and inertia: the arrays of its exposed signals.
    """

    currents: Callable[..., np.ndarray]
    arguments: tuple[object, ...]
    commanded: Callable[..., None] | None = None
    commanded_arguments: tuple[object, ...] = ()


class LawController(Controller):
    """A controller whose `currents` and `commanded` are laws (`form`), so that the compiled loop runs it too."""

    form: CompiledForm

    def currents(self, m: Measurement, ref: ReferenceSample) -> np.ndarray:
        """Motor currents (n, joints) [A] by the law of `form`."""
        form = self.form
        return form.currents(m.q, m.qd, m.qdd, m.torque, ref.q, ref.qd, ref.qdd, *form.arguments)

    def commanded(self, current: np.ndarray) -> None:
        """What the saturated drive applied, to the law of `form` (if it has one)."""
        if self.form.commanded is not None:
            self.form.commanded(current, *self.form.commanded_arguments)

    def compiled(self) -> CompiledForm:
        return self.form


def model_param() -> str:
    """The `model` parameter of a model-based controller: whose dynamics it computes."""
    return param("plant", choices=MODEL_SOURCES,
                 help="whose dynamics the controller computes: plant (the simulated arm, payload included) "
                      "or nominal (the MJCF's arm: a payload change is then a disturbance it is not told about)")


def _parameters_of_another(cls: type[Controller]) -> str | None:
    """Why a controller class's parameters do not name it as their part (scenarios find the controller by it)."""
    part = cls.parameters.part
    if part == cls.name:
        return None
    return (f"takes {cls.parameters.__name__}, whose part is {part!r}, not its name {cls.name!r}: set part = "
            f"{cls.name!r} in its Parameters class")


CONTROLLERS: Registry[Controller] = Registry("controller", "afc_mujoco.controllers", lambda: Controller,
                                              required=("label", "color", "parameters"), check=_parameters_of_another)
