"""An arm is its MJCF file: which file, read and checked against the conventions on load.

The conventions (README, "Bring your own arm"), checked by `describe`; a file that breaks one is
an `ArmError` naming what is missing and where:

- the arm's joints are hinges or slides in one serial chain from the world, declared in chain
  order (dof order = chain order);
- one `<motor>` per joint, in joint order, `gear` = the motor's torque constant Kt [N m/A or N/A],
  so that control = motor current [A];
- one `<jointactuatorfrc>` sensor per joint (the joint-torque sensor);
- a site `tip` (the end point) and a body `payload` whose centre of mass is at the tip;
- optional: the arm's protocol path as `<custom>` numerics `afc_path_centre` (x y z) [m],
  `afc_path_axes` (u, v: two orthonormal in-plane directions), `afc_path_radius` [m] and
  `afc_path_speed` [m/s] (absent: the paper's circle); a keyframe `home` (the posture the inverse
  kinematics starts from and, for a redundant arm, returns to; absent: qpos0); a world site
  `spring_anchor` and a tendon `spring` to `tip` (absent: added when the batch is built).
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from afc_mujoco.arms.path import CirclePath
from afc_mujoco.errors import AfcMujocoError

SHIPPED_ARMS = {"two_link": "two_link_arm.xml", "three_link": "three_link_arm.xml", "puma560": "puma560.xml"}
DEFAULT_ARM = "two_link"
PATH_NUMERICS = ("afc_path_centre", "afc_path_axes", "afc_path_radius", "afc_path_speed")
_TIP_TOLERANCE_M = 1e-9


class ArmError(AfcMujocoError, ValueError):
    """An arm name or MJCF file that cannot be used: the message says what is missing and where."""


def models_folder() -> Path:
    """The folder of the shipped MJCF files: `afc_mujoco/models` in an installed wheel, `models/` beside
    the package in the source tree."""
    package = Path(__file__).resolve().parents[1]
    for folder in (package / "models", package.parent / "models"):
        if (folder / SHIPPED_ARMS[DEFAULT_ARM]).is_file():
            return folder
    raise ArmError(f"the shipped arm files are missing: no {SHIPPED_ARMS[DEFAULT_ARM]} beside {package}")


@dataclass(frozen=True)
class Arm:
    """Which arm: its name (a shipped arm's, or the file's stem), its file and the file's SHA-256.

    Small and hashable, so that scenarios holding it batch, compare and pickle cheaply; what the
    file says is `description` (read once per process).
    """

    name: str
    file: str
    sha256: str

    @property
    def description(self) -> ArmDescription:
        """The arm as its file describes it (checked against the conventions)."""
        return describe(self.file, self.sha256)

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.description.joints)

    def load_model(self) -> mujoco.MjModel:
        """The single arm as written in its file."""
        return mujoco.MjModel.from_xml_path(self.file)

    def spec(self) -> mujoco.MjSpec:
        """The arm's MjSpec, to edit before compiling."""
        return mujoco.MjSpec.from_file(self.file)


@functools.cache
def load_arm(reference: str = DEFAULT_ARM) -> Arm:
    """The arm a name (`two_link`, `three_link`, `puma560`) or an MJCF file path names, checked."""
    if reference in SHIPPED_ARMS:
        file, name = models_folder() / SHIPPED_ARMS[reference], reference
    else:
        file = Path(reference)
        if file.suffix.lower() != ".xml":
            raise ArmError(f"unknown arm '{reference}': give one of {', '.join(SHIPPED_ARMS)} or an MJCF .xml file")
        if not file.is_file():
            raise ArmError(f"arm file '{reference}' does not exist")
        name = file.stem
    try:
        content = file.read_bytes()
    except OSError as error:
        raise ArmError(f"arm file '{reference}' cannot be read: {error.strerror}") from None
    arm = Arm(name=name, file=str(file.resolve()), sha256=hashlib.sha256(content).hexdigest())
    arm.description  # noqa: B018 - check the conventions now, before any scenario holds the arm
    return arm


def default_arm() -> Arm:
    """The paper's two-link arm."""
    return load_arm(DEFAULT_ARM)


@dataclass(frozen=True)
class ArmDescription:
    """What an arm's file says, in dof order.

    joints: names; slide: True for slide joints [m] (else hinges [rad]); motor_gear: Kt (joints,);
    payload_mass_kg: the payload body's mass; path: the protocol path; home: the posture (joints,)
    [rad or m]; ranges: (joints, 2) joint limits, ±inf where a joint has none.
    """

    joints: tuple[str, ...]
    slide: tuple[bool, ...]
    motor_gear: tuple[float, ...]
    payload_mass_kg: float
    path: CirclePath
    home: tuple[float, ...]
    ranges: tuple[tuple[float, float], ...]

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return len(self.joints)


@functools.cache
def describe(file: str, sha256: str) -> ArmDescription:
    """Read and check an arm file (sha256 keys the cache: a changed file is read again)."""
    where = f"arm file '{file}'"
    try:
        model = mujoco.MjModel.from_xml_path(file)
    except ValueError as error:
        message = " ".join(str(error).split())
        raise ArmError(f"{where}: MuJoCo cannot load it: {message}") from None
    joints = _joints(model, where)
    gear = _motors(model, joints, where)
    _torque_sensors(model, joints, where)
    for kind, name in (("site", "tip"), ("body", "payload")):
        if mujoco.mj_name2id(model, getattr(mujoco.mjtObj, f"mjOBJ_{kind.upper()}"), name) < 0:
            raise ArmError(f"{where}: no {kind} named '{name}' (the {'end point' if name == 'tip' else 'payload'})")
    home = _home(model)
    _check_payload_at_tip(model, home, where)
    ranges = tuple((float(lo), float(hi)) if limited else (-np.inf, np.inf)
                   for (lo, hi), limited in zip(model.jnt_range[joints], model.jnt_limited[joints], strict=True))
    return ArmDescription(
        joints=tuple(model.joint(j).name for j in joints),
        slide=tuple(bool(model.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE) for j in joints),
        motor_gear=gear,
        payload_mass_kg=float(model.body("payload").mass[0]),
        path=_path(model, where),
        home=tuple(float(x) for x in home),
        ranges=ranges,
    )


def _joints(model: mujoco.MjModel, where: str) -> list[int]:
    """The joint ids in dof order, checked: hinges/slides, one serial chain."""
    if model.njnt == 0:
        raise ArmError(f"{where}: the arm has no joints")
    allowed = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for j in range(model.njnt):
        if int(model.jnt_type[j]) not in allowed:
            raise ArmError(f"{where}: joint '{model.joint(j).name or j}' is not a hinge or a slide (no free or ball joints)")
    joints = sorted(range(model.njnt), key=lambda j: model.jnt_dofadr[j])
    for previous, joint in zip(joints, joints[1:], strict=False):
        body, ancestor = model.jnt_bodyid[joint], model.jnt_bodyid[previous]
        while body != ancestor and body != 0:
            body = model.body_parentid[body]
        if body != ancestor:
            raise ArmError(f"{where}: joint '{model.joint(joint).name}' does not follow joint "
                           f"'{model.joint(previous).name}' in one serial chain")
    return joints


def _motors(model: mujoco.MjModel, joints: list[int], where: str) -> tuple[float, ...]:
    """Kt of each joint's motor, checked: one motor per joint, in joint order."""
    gear = []
    for position, joint in enumerate(joints):
        name = model.joint(joint).name
        drives = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                  and model.actuator_trnid[a, 0] == joint]
        if len(drives) != 1:
            raise ArmError(f"{where}: joint '{name}' needs exactly one <motor joint=\"{name}\">, found {len(drives)}")
        actuator = drives[0]
        if actuator != position:
            raise ArmError(f"{where}: the motor of joint '{name}' must be actuator {position} (motors in joint order)")
        if (model.actuator_gaintype[actuator] != mujoco.mjtGain.mjGAIN_FIXED or model.actuator_gainprm[actuator, 0] != 1
                or model.actuator_biastype[actuator] != mujoco.mjtBias.mjBIAS_NONE
                or model.actuator_dyntype[actuator] != mujoco.mjtDyn.mjDYN_NONE):
            raise ArmError(f"{where}: the actuator of joint '{name}' must be a plain <motor> (gear = Kt)")
        if not model.actuator_gear[actuator, 0] > 0:
            raise ArmError(f"{where}: the motor of joint '{name}' needs gear = Kt > 0")
        gear.append(float(model.actuator_gear[actuator, 0]))
    if model.nu != len(joints):
        raise ArmError(f"{where}: {model.nu} actuators for {len(joints)} joints (one motor per joint)")
    return tuple(gear)


def _torque_sensors(model: mujoco.MjModel, joints: list[int], where: str) -> None:
    for joint in joints:
        found = torque_sensors_of(model, joint)
        if len(found) != 1:
            name = model.joint(joint).name
            raise ArmError(f"{where}: joint '{name}' needs one <jointactuatorfrc joint=\"{name}\"/> sensor, "
                           f"found {len(found)}")


def torque_sensors_of(model: mujoco.MjModel, joint: int) -> list[int]:
    """The ids of the joint-torque sensors (`jointactuatorfrc`) of joint id `joint` (one in a checked arm)."""
    found = (model.sensor_type == mujoco.mjtSensor.mjSENS_JOINTACTFRC) & (model.sensor_objid == joint)
    return [int(s) for s in np.flatnonzero(found)]  # (a Python loop over the sensors: 2 ms per joint at 250 arms)


def _home(model: mujoco.MjModel) -> np.ndarray:
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    return model.key_qpos[key].copy() if key >= 0 else model.qpos0.copy()


def _check_payload_at_tip(model: mujoco.MjModel, home: np.ndarray, where: str) -> None:
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    for q in (home, home + rng.uniform(-0.5, 0.5, home.shape)):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        offset = np.linalg.norm(data.xipos[model.body("payload").id] - data.site_xpos[model.site("tip").id])
        if offset > _TIP_TOLERANCE_M:
            raise ArmError(f"{where}: the payload body's centre of mass is {offset:.3g} m from site 'tip' "
                           "(it must be at the tip)")


def _path(model: mujoco.MjModel, where: str) -> CirclePath:
    present = [name for name in PATH_NUMERICS if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name) >= 0]
    if not present:
        return CirclePath()
    missing = [name for name in PATH_NUMERICS if name not in present]
    if missing:
        raise ArmError(f"{where}: custom numeric {missing[0]} is missing (give all of {', '.join(PATH_NUMERICS)})")
    values = {name: tuple(float(x) for x in model.numeric(name).data) for name in PATH_NUMERICS}
    for name, size in zip(PATH_NUMERICS, (3, 6, 1, 1), strict=True):
        if len(values[name]) != size:
            raise ArmError(f"{where}: custom numeric {name} needs {size} numbers, has {len(values[name])}")
    try:
        return CirclePath(centre_m=values["afc_path_centre"], axes=values["afc_path_axes"],
                          radius_m=values["afc_path_radius"][0], speed_m_s=values["afc_path_speed"][0])
    except ValueError as error:
        raise ArmError(f"{where}: {error}") from None
