"""The registries and the parameters: a user's part loaded from outside the package runs as a built-in one
does (bit for bit when it is the same law), unknown names and broken references are one-line PartErrors,
and parameter dataclasses check and coerce their values.
"""

from __future__ import annotations

import dataclasses
import math
import textwrap

import numpy as np
import pytest

from afc_mujoco.controllers import CONTROLLERS, AFCGains, PDGains, PIDGains
from afc_mujoco.disturbances import DISTURBANCES, ConstantTorque, HarmonicForce, JointFriction, Spring
from afc_mujoco.errors import PartError
from afc_mujoco.parameters import Parameters, param
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

SETTINGS = SimulationSettings(timestep_s=0.001, integrator="rk4", duration_s=0.8)


USER_PD = '''
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers import CONTROLLERS, Controller
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class UserPDGains(Parameters):
    part = "user_pd"
    kp: float = param(700.0, unit="N m/rad", low=0.0, low_open=True, help="position gain")
    kd: float = param(2.5, unit="N m s/rad", low=0.0, low_open=True, help="velocity gain")


{decorator}
class UserPD(Controller):
    name = "user_pd"
    label = "user PD"
    color = (0, 0, 0)
    parameters = UserPDGains

    def __init__(self, params, context):
        super().__init__(params, context)
        self.kp, self.kd, self.kt = self.per_joint("kp"), self.per_joint("kd"), context.kt

    def currents(self, m, ref):
        return (self.kp * (ref.q - m.q) + self.kd * (ref.qd - m.qd)) / self.kt


class NotAController:
    name = "nope"


ratio = 1.0
'''


def _write(path, text: str):
    path.write_text(textwrap.dedent(text))
    return path


def _same(a, b) -> None:
    assert (a.stable, a.diverged_at_s, a.metrics) == (b.stable, b.diverged_at_s, b.metrics)
    for field in dataclasses.fields(a.traces):
        x, y = getattr(a.traces, field.name), getattr(b.traces, field.name)
        if x is None or y is None:
            assert x is None and y is None, field.name
        else:
            np.testing.assert_array_equal(x, y, err_msg=field.name)


# --- 1. a user's part from a file outside the package ------------------------------------------------


@pytest.mark.parametrize("decorated", [False, True])
def test_user_controller_from_a_file_runs_as_the_built_in_pd(tmp_path, decorated):
    """The same law as PDController, from a file in tmp_path: the same results bit for bit, alone and in a
    batch beside the built-in PD, under the paper's three disturbances."""
    source = USER_PD.format(decorator="@CONTROLLERS.register" if decorated else "")
    path = _write(tmp_path / "my_controller.py", source)
    assert "user_pd" not in CONTROLLERS.names()
    cls = CONTROLLERS.get(f"{path}:UserPD")
    assert cls.__name__ == "UserPD" and CONTROLLERS.get("user_pd") is cls
    assert CONTROLLERS.get(f"{path}:UserPD") is cls  # loading twice is the same class
    disturbances = (ConstantTorque(), Spring(), HarmonicForce())
    user = Scenario(controller=cls.parameters(kp=650.0, kd=3.0), disturbances=disturbances, simulation=SETTINGS)
    built_in = Scenario(controller=PDGains(kp=650.0, kd=3.0), disturbances=disturbances, simulation=SETTINGS)
    (alone,) = simulate([user], keep_traces=True)
    (reference,) = simulate([built_in], keep_traces=True)
    assert alone.stable and alone.metrics.mean_error_m > 1e-4  # a PD under these loads: a real error
    _same(alone, reference)
    together = simulate([user, built_in], keep_traces=True)
    _same(together[0], reference)
    _same(together[1], reference)
    assert together[0].scenario.controller_name == "user_pd"


def test_user_controller_from_an_importable_module(tmp_path, monkeypatch):
    _write(tmp_path / "user_parts_pd.py", USER_PD.format(decorator=""))
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = CONTROLLERS.get("user_parts_pd:UserPD")
    (result,) = simulate([Scenario(controller=cls.parameters(), simulation=SETTINGS)])
    (reference,) = simulate([Scenario(controller=PDGains(), simulation=SETTINGS)])
    assert result.metrics == reference.metrics


USER_TORQUE = '''
from dataclasses import dataclass

from afc_mujoco.disturbances import Applier, Disturbance
from afc_mujoco.parameters import param


@dataclass(frozen=True, kw_only=True)
class UserTorque(Disturbance):
    name = "user_torque"
    label = "user torque"
    controller_sees = "nothing"
    torque_nm: tuple[float, ...] = param((10.0, 10.0), unit="N m", length=2, help="joint torque")


class _Applier(Applier):
    def start(self):
        qfrc = self.batch.reshape(self.data.qfrc_applied)
        for arm, d in enumerate(self.per_arm):
            if d is not None:
                qfrc[arm] = d.torque_nm

    def freeze(self, arms):
        self.batch.reshape(self.data.qfrc_applied)[arms] = 0.0


UserTorque.applier = _Applier
'''


def test_user_disturbance_from_a_file_acts_as_the_built_in_torque(tmp_path):
    path = _write(tmp_path / "my_torque.py", USER_TORQUE)
    kind = DISTURBANCES.get(f"{path}:UserTorque")
    assert DISTURBANCES.get("user_torque") is kind and kind.part == "user_torque"
    user = Scenario(controller=AFCGains(), disturbances=(kind(torque_nm=(-3.0, 6.0)),), simulation=SETTINGS)
    built_in = Scenario(controller=AFCGains(), disturbances=(ConstantTorque(torque_nm=(-3.0, 6.0)),),
                        simulation=SETTINGS)
    undisturbed = Scenario(controller=AFCGains(), simulation=SETTINGS)
    results = simulate([user, built_in, undisturbed], keep_traces=True)
    _same(results[0], results[1])
    assert results[0].metrics != results[2].metrics  # it did act


# --- 2. unknown names and broken references ---------------------------------------------------------


@pytest.mark.parametrize(("registry", "typo", "meant"), [
    (CONTROLLERS, "afcc", "afc"), (CONTROLLERS, "tdcc", "tdc"), (CONTROLLERS, "ptd", "pd"),
    (DISTURBANCES, "frction", "friction"), (DISTURBANCES, "payloads", "payload"), (DISTURBANCES, "sprng", "spring"),
])
def test_unknown_name_suggests_the_nearest(registry, typo, meant):
    with pytest.raises(PartError) as error:
        registry.get(typo)
    message = str(error.value)
    assert f"did you mean '{meant}'?" in message and f"'{typo}'" in message and registry.kind in message
    assert "\n" not in message


def test_unknown_name_far_from_all_lists_the_known_ones():
    with pytest.raises(PartError) as error:
        CONTROLLERS.get("xyzzy")
    assert "known: afc, pd" in str(error.value)


def _one_line_error(reference: str, registry=CONTROLLERS) -> str:
    with pytest.raises(PartError) as error:
        registry.get(reference)
    message = str(error.value)
    assert "\n" not in message and message
    return message


def test_broken_references_are_one_line_part_errors(tmp_path):
    path = _write(tmp_path / "parts.py", USER_PD.format(decorator=""))
    assert "does not exist" in _one_line_error(f"{tmp_path}/missing.py:UserPD")
    assert "has no 'Missing'" in _one_line_error(f"{path}:Missing")
    assert "has no 'ratio'" not in _one_line_error(f"{path}:ratio")  # a number is not a class either
    assert "is not a controller" in _one_line_error(f"{path}:ratio")
    assert "is not a controller" in _one_line_error(f"{path}:NotAController")
    assert "cannot be imported" in _one_line_error("user_parts_no_such_module:UserPD")
    assert "must be module:Class" in _one_line_error(f"{path}:")
    broken = _write(tmp_path / "broken.py", "x = 1 / 0\n")
    assert "fails on import: ZeroDivisionError" in _one_line_error(f"{broken}:X")
    syntax = _write(tmp_path / "syntax.py", "def (:\n")
    assert "fails on import: SyntaxError" in _one_line_error(f"{syntax}:X")


def test_a_disturbance_is_not_a_controller_nor_the_reverse(tmp_path):
    torque = _write(tmp_path / "torque_part.py", USER_TORQUE)
    assert "is not a controller" in _one_line_error(f"{torque}:UserTorque")
    pd = _write(tmp_path / "pd_part.py", USER_PD.format(decorator=""))
    assert "is not a disturbance" in _one_line_error(f"{pd}:UserPD", DISTURBANCES)


def test_a_user_part_may_not_take_a_built_in_name(tmp_path):
    source = USER_PD.format(decorator="").replace('name = "user_pd"', 'name = "pd"')
    path = _write(tmp_path / "clash.py", source)
    message = _one_line_error(f"{path}:UserPD")
    assert "two controllers are named 'pd'" in message
    assert CONTROLLERS.get("pd").__module__ == "afc_mujoco.controllers.pd"


def test_a_part_needs_a_usable_name(tmp_path):
    source = USER_PD.format(decorator="").replace('name = "user_pd"', 'name = "2 fast"')
    path = _write(tmp_path / "bad_name.py", source)
    assert "needs a name" in _one_line_error(f"{path}:UserPD")


def test_a_controller_whose_parameters_name_another_part_is_refused(tmp_path):
    """A subclass that only renames a built-in controller would take its parameters, which name the built-in
    part: its scenarios would run the built-in one."""
    path = _write(tmp_path / "renamed.py", "from afc_mujoco.controllers.pd import PDController\n\n\n"
                                           "class Renamed(PDController):\n    name, label = 'renamed', 'renamed PD'\n")
    message = _one_line_error(f"{path}:Renamed")
    assert "takes PDGains, whose part is 'pd', not its name 'renamed': set part = 'renamed'" in message
    assert "renamed" not in CONTROLLERS.names()


def test_a_failed_import_can_be_retried_after_the_fix(tmp_path):
    path = _write(tmp_path / "later.py", "raise RuntimeError('not yet')\n")
    assert "not yet" in _one_line_error(f"{path}:UserPD")
    _write(path, USER_PD.format(decorator=""))
    assert CONTROLLERS.get(f"{path}:UserPD").name == "user_pd"


# --- 3. parameters ------------------------------------------------------------------------------------


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        AFCGains(gain=1.0)
    with pytest.raises(TypeError):
        PDGains(kp=1.0, ki=2.0)
    with pytest.raises(TypeError):
        ConstantTorque(torque=1.0)


@pytest.mark.parametrize(("build", "where"), [
    (lambda: Scenario(disturbances=(ConstantTorque(torque_nm=(1.0, 2.0, 3.0)),)), "torque.torque_nm"),
    (lambda: ConstantTorque(torque_nm=()), "torque.torque_nm"),
    (lambda: ConstantTorque(torque_nm=5.0), "torque.torque_nm"),
    (lambda: Scenario(disturbances=(Spring(anchor_m=(0.1, 0.2, 0.0, 1.0)),)), "spring.anchor_m"),
    (lambda: Scenario(disturbances=(HarmonicForce(direction=(1.0,)),)), "harmonic.direction"),
    (lambda: HarmonicForce(direction=(0.0, 0.0)), "harmonic.direction"),
    (lambda: ConstantTorque(torque_nm=(1.0, "2")), "torque.torque_nm"),
    (lambda: ConstantTorque(torque_nm=(1.0, math.nan)), "torque.torque_nm"),
])
def test_bad_vectors_are_part_errors(build, where):
    with pytest.raises(PartError) as error:
        build()
    assert where in str(error.value) and "\n" not in str(error.value)


def test_ints_are_coerced_to_float():
    gains = PDGains(kp=700, kd=3)
    assert type(gains.kp) is float and type(gains.kd) is float and gains == PDGains(kp=700.0, kd=3.0)
    assert type(AFCGains(c=1).c) is float
    torque = ConstantTorque(torque_nm=(10, -5))
    assert torque.torque_nm == (10.0, -5.0) and all(type(v) is float for v in torque.torque_nm)
    assert torque == ConstantTorque(torque_nm=(10.0, -5.0))
    assert hash(torque) == hash(ConstantTorque(torque_nm=(10.0, -5.0)))
    assert torque.values() == {"torque_nm": [10.0, -5.0]} and type(torque.values()["torque_nm"][0]) is float
    listed = ConstantTorque(torque_nm=[1, 2])  # a list (TOML) becomes the tuple
    assert listed.torque_nm == (1.0, 2.0) and isinstance(listed.torque_nm, tuple)


@pytest.mark.parametrize(("build", "where"), [
    (lambda: AFCGains(kp=True), "afc.kp"),  # a bool is not a number
    (lambda: AFCGains(feedforward=1), "afc.feedforward"),  # nor a number a bool
    (lambda: AFCGains(model="exact"), "afc.model"),
    (lambda: AFCGains(kp="750"), "afc.kp"),
    (lambda: PIDGains(integral_limit_nm=0.0), "pid.integral_limit_nm"),  # above 0, not at
    (lambda: JointFriction(coulomb_nm=-0.1), "friction.coulomb_nm"),
    (lambda: JointFriction(viscous_nm_s_per_rad=1e5), "friction.viscous_nm_s_per_rad"),  # above the cap
    (lambda: ConstantTorque(torque_nm=(2e4, 0.0)), "torque.torque_nm"),
    (lambda: HarmonicForce(direction=(0.0, 0.0)), "harmonic.direction"),
    (lambda: HarmonicForce(frequency_rad_s=math.inf), "harmonic.frequency_rad_s"),
])
def test_bad_values_name_the_parameter(build, where):
    with pytest.raises(PartError) as error:
        build()
    assert where in str(error.value) and "\n" not in str(error.value)


def test_choices_are_listed_in_the_error():
    with pytest.raises(PartError, match="plant, nominal"):
        AFCGains(model="exact")


def test_parameters_are_frozen():
    gains = AFCGains()
    with pytest.raises(dataclasses.FrozenInstanceError):
        gains.kp = 1.0  # type: ignore[misc]


def test_a_field_without_param_is_refused():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Sloppy(Parameters):
        part = "sloppy"
        gain: float = 1.0

    with pytest.raises(TypeError, match="not declared with param"):
        Sloppy()


def test_user_parameters_are_checked_like_built_in_ones():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Mine(Parameters):
        part = "mine"
        gain: float = param(1.0, low=0.0, low_open=True, help="a gain")
        offset: tuple[float, ...] = param((0.0, 0.0), length=2, help="an offset")

    assert Mine(gain=2).gain == 2.0 and type(Mine(gain=2).gain) is float
    with pytest.raises(PartError, match=r"mine\.gain"):
        Mine(gain=-1.0)
    with pytest.raises(PartError, match=r"mine\.offset"):
        Mine(offset=(1.0,))
