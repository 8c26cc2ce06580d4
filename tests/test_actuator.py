"""The drive and the control rate against closed forms: the current limit, anti-windup at a saturated drive
(PID's conditional integration, TDC's and DOB's remembered torque), the motor's true Kt against the
equations of motion, the current loop's first-order lag, the drive's pure delay (and a diverged arm's
delayed drive stopping with it), control_substeps, and bad settings as one-line CLI errors.

A `ScheduledCurrent` controller defined here commands a known current (0 before call `start_call`, then
current_a + ramp_a × call), so the drive's response can be compared with its closed form."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import closed_form as cf
import numpy as np
import pytest

from afc_mujoco.controllers import CONTROLLERS, AFCGains, Controller, DOBGains, Measurement, PDGains, PIDGains, TDCGains
from afc_mujoco.disturbances import ConstantTorque
from afc_mujoco.parameters import Parameters, param
from afc_mujoco.sensors.settings import PRESETS, ActuatorSettings, SensorSettings
from afc_mujoco.sim.scenario import Scenario, ScenarioError, SimulationSettings
from afc_mujoco.sim.simulation import simulate
from afc_mujoco.sweep.spec import build_spec

H_S = 0.001
TORQUE_10 = (ConstantTorque(torque_nm=(10.0, 10.0)),)  # needs 10 / 0.263 = 38 A per joint in steady state


def _settings(duration_s: float, substeps: int = 1) -> SimulationSettings:
    return SimulationSettings(timestep_s=H_S, integrator="rk4", duration_s=duration_s, control_substeps=substeps)


@dataclasses.dataclass(frozen=True, kw_only=True)
class ScheduleGains(Parameters):
    """A current schedule: 0 before call start_call, then current_a + ramp_a × call, on both joints."""

    part = "test_schedule"
    current_a: float = param(0.2, unit="A", low=-100.0, high=100.0, help="current from start_call on")
    ramp_a: float = param(0.0, unit="A", low=-1.0, high=1.0, help="added per call")
    start_call: int = param(0, unit="calls", low=0, high=10**6, help="the call of the step")


class ScheduledCurrent(Controller):
    name = "test_schedule"
    label = "schedule"
    color = (0, 0, 0)
    parameters = ScheduleGains

    def __init__(self, params, context):
        super().__init__(params, context)
        self.level, self.ramp, self.start = (self.per_joint(f) for f in ("current_a", "ramp_a", "start_call"))
        self.calls = 0

    def currents(self, m, ref):
        out = np.where(self.calls >= self.start, self.level + self.ramp * self.calls, 0.0)
        self.calls += 1
        return out


@pytest.fixture(autouse=True)
def schedule_registered(monkeypatch):
    """ScheduledCurrent is a registered controller during each test, and gone after it."""
    monkeypatch.setattr(CONTROLLERS, "_parts", dict(CONTROLLERS._parts))
    CONTROLLERS.register(ScheduledCurrent)


def _schedule(duration_s=0.3, substeps=1, actuator=ActuatorSettings(), **gains) -> Scenario:
    return Scenario(controller=ScheduleGains(**gains), actuator=actuator, simulation=_settings(duration_s, substeps))


# --- the current limit and anti-windup ---------------------------------------------------------------


@pytest.mark.parametrize("name", ["afc", "pd", "pid", "ctc", "tdc", "dob"])
@pytest.mark.parametrize("lag_s", [0.0, 5e-4])
def test_applied_current_never_exceeds_the_limit(name, lag_s):
    """Under 10 N m on each joint (38 A to hold) with a 30 A drive: every applied current is within ±30 A,
    and the limit is reached (so the check can fail); the same with a current-loop lag."""
    limit = 30.0
    scenario = Scenario(controller=CONTROLLERS.get(name).parameters(), disturbances=TORQUE_10,
                        actuator=ActuatorSettings(current_limit_a=limit, current_lag_s=lag_s), simulation=_settings(0.3))
    (result,) = simulate([scenario], keep_traces=True)
    current = result.traces.current_a
    assert np.abs(current).max() <= limit
    assert np.abs(current).max() > limit * (1 - 1e-6)
    if result.stable:
        assert result.peak_current_a <= limit


@pytest.fixture
def pid_calls(monkeypatch):
    """Each PID call: (integral before, its unsaturated command, the measured q, integral after `commanded`)."""
    cls = CONTROLLERS.get("pid")
    calls: list[dict[str, np.ndarray]] = []
    original_currents, original_commanded = cls.currents, cls.commanded

    def currents(self, m, ref):
        before = self.integral.copy()
        out = original_currents(self, m, ref)
        calls.append({"before": before, "asked": out.copy(), "q": np.array(m.q), "ref": np.array(ref.q),
                      "after": self.integral.copy(), "bound": self.integral_bound.copy()})
        return out

    def commanded(self, current):
        original_commanded(self, current)
        calls[-1]["after"] = self.integral.copy()

    monkeypatch.setattr(cls, "currents", currents)
    monkeypatch.setattr(cls, "commanded", commanded)
    return calls


def test_pid_integrates_only_while_the_drive_is_not_saturated(pid_calls):
    """PID under 2 N m (it asks for up to 10.8 A) with an 8.5 A drive: at every instant the integral after the
    drive has answered is the one before where the command was cut (conditional integration), and before +
    e·h, clamped, elsewhere; without the limit the same PID asks for more and its integral ends elsewhere."""
    limit = 8.5
    scenario = Scenario(controller=PIDGains(), disturbances=(ConstantTorque(torque_nm=(2.0, 2.0)),),
                        actuator=ActuatorSettings(current_limit_a=limit), simulation=_settings(0.5))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    saturated = np.array([np.abs(c["asked"][0]) > limit for c in pid_calls])  # (J, joints)
    assert saturated.sum() > 200 and (~saturated).sum() > 200  # both regimes seen (measured: 303 saturated)
    for j, c in enumerate(pid_calls):
        integrated = np.clip(c["before"] + (c["ref"] - c["q"]) * H_S, -c["bound"], c["bound"])
        expected = np.where(saturated[j], c["before"], integrated)  # (1, joints)
        np.testing.assert_allclose(c["after"], expected, rtol=1e-12, atol=1e-15, err_msg=f"instant {j}")
    np.testing.assert_array_equal(np.abs(result.traces.current_a)[saturated], limit)
    wound = pid_calls[-1]["after"].copy()
    pid_calls.clear()
    simulate([dataclasses.replace(scenario, actuator=ActuatorSettings())])
    unlimited = np.array([np.abs(c["asked"]).max() for c in pid_calls])
    assert unlimited.max() > 10.0
    assert not np.allclose(pid_calls[-1]["after"], wound, rtol=1e-3)  # and its integral ends elsewhere


@pytest.mark.parametrize("gains", [TDCGains(), DOBGains()], ids=["tdc", "dob"])
def test_tdc_and_dob_remember_the_torque_the_drive_applied(monkeypatch, gains):
    """Under 10 N m with a 42 A drive (they ask for up to 61 / 46 A at the start): at every instant k ≥ 1 the
    τ_{k−1} TDC / DOB use is Kt × the current the drive applied at k − 1, cut where saturated, not the torque
    they asked for."""
    cls = CONTROLLERS.get(gains.part)
    remembered, asked = [], []
    original = cls.currents

    def currents(self, m, ref):
        remembered.append(self.torque.copy()[0])
        out = original(self, m, ref)
        asked.append(out.copy()[0])
        return out

    monkeypatch.setattr(cls, "currents", currents)
    scenario = Scenario(controller=gains, disturbances=TORQUE_10, actuator=ActuatorSettings(current_limit_a=42.0),
                        simulation=_settings(0.4))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    current, remembered, asked = result.traces.current_a, np.array(remembered), np.array(asked)
    saturated = np.abs(asked) > 42.0
    assert saturated[:-1].sum() > 5
    np.testing.assert_array_equal(remembered[0], 0.0)
    np.testing.assert_allclose(remembered[1:], cf.KT * current[:-1], rtol=1e-12, atol=1e-12)
    # where saturated, what it asked for is not what it remembers
    assert np.abs(cf.KT * asked[:-1][saturated[:-1]] - remembered[1:][saturated[:-1]]).min() > 1e-3


# --- the motor's true Kt ------------------------------------------------------------------------------


def _motion_residual(traces, motor_torque):
    """motor torque + 10 N m − (H q̈ + c) over each step, closed form at the step's midpoint (O(h²))."""
    n = len(traces.current_a)
    k = np.arange(1, n + 1)
    qdd = (traces.qd[k] - traces.qd[k - 1]) / H_S
    q_mid, qd_mid = 0.5 * (traces.q[k] + traces.q[k - 1]), 0.5 * (traces.qd[k] + traces.qd[k - 1])
    inertial = np.einsum("kij,kj->ki", cf.inertia_matrix(q_mid[:, 1]), qdd) + cf.coriolis(q_mid, qd_mid)
    return motor_torque + 10.0 - inertial


@pytest.mark.parametrize("kt_error", [-0.1, 0.25])
def test_kt_error_is_the_motor_s_true_torque_constant(kt_error):
    """The torque sensor reads (1 + kt_error)·Kt·I (to 1e-12), and it is that torque that moves the arm: the
    closed-form equations of motion balance with it to the midpoint rule's 1e-4 N m (measured 2.8e-5 N m),
    and miss by more than 0.5 N m with the nominal Kt·I. The controller assumes the nominal Kt."""
    scenario = Scenario(controller=AFCGains(), disturbances=TORQUE_10, actuator=ActuatorSettings(kt_error=kt_error),
                        simulation=_settings(0.5))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    tr = result.traces
    np.testing.assert_allclose(tr.torque_measured_nm, (1 + kt_error) * cf.KT * tr.current_a, rtol=1e-12, atol=1e-12)
    assert np.abs(_motion_residual(tr, tr.torque_measured_nm)).max() < 1e-4
    assert np.abs(_motion_residual(tr, cf.KT * tr.current_a)).max() > 0.5


# --- the current loop's lag and the drive's delay -----------------------------------------------------


@pytest.mark.parametrize("substeps", [1, 4])
def test_current_lag_is_the_first_order_step_response(substeps):
    """A step from 0 to 0.3 A at step 20 through a 2 ms lag (h = 1 ms): the applied current of step k ≥ 20 is
    0.3 (1 − (1 − β)^(k − 19)), β = 1 − exp(−h/τ), per physics step also when the command is held over 4
    steps; the torque sensor reads Kt × that current."""
    tau = 2e-3
    start = 20 // substeps
    (result,) = simulate([_schedule(0.2, substeps, ActuatorSettings(current_lag_s=tau), current_a=0.3,
                                    start_call=start)], keep_traces=True)
    assert result.stable
    tr = result.traces
    beta = 1 - math.exp(-H_S / tau)
    k = np.arange(len(tr.current_a))
    expected = np.where(k >= 20, 0.3 * (1 - (1 - beta) ** (k - 19)), 0.0)
    np.testing.assert_allclose(tr.current_a, np.stack([expected, expected], 1), rtol=1e-12, atol=1e-15)
    assert tr.current_a[20, 0] == pytest.approx(0.3 * 0.3935, rel=1e-4)  # 1 − e^(−1/2)
    np.testing.assert_allclose(tr.torque_measured_nm, cf.KT * tr.current_a, rtol=1e-12, atol=1e-15)


def test_drive_delay_shows_the_command_late():
    """A ramp 0.1 + 0.0005·k A through a 5 ms drive delay (h = 1 ms): the torque sensor reads Kt × the
    command of 5 steps before, and nothing in the first 5 steps."""
    (result,) = simulate([_schedule(0.3, actuator=ActuatorSettings(delay_s=0.005), current_a=0.1, ramp_a=0.0005)],
                         keep_traces=True)
    assert result.stable
    tr = result.traces
    np.testing.assert_allclose(tr.current_a[:, 0], 0.1 + 0.0005 * np.arange(len(tr.current_a)), rtol=1e-12)
    np.testing.assert_array_equal(tr.torque_measured_nm[:5], 0.0)
    np.testing.assert_allclose(tr.torque_measured_nm[5:], cf.KT * tr.current_a[:-5], rtol=1e-12, atol=1e-15)


def test_a_diverged_arm_with_a_delayed_drive_is_frozen_at_rest():
    """PD through a 5 ms drive delay diverges (at 87 ms); from then on it is at rest at its last good pose
    although its drive still held 5 ms of commands, and the arm beside it runs as it does alone."""
    delayed = Scenario(controller=PDGains(), actuator=ActuatorSettings(delay_s=0.005), simulation=_settings(0.3))
    healthy = Scenario(controller=PDGains(), actuator=ActuatorSettings(delay_s=0.001), simulation=_settings(0.3))
    bad, good = simulate([delayed, healthy], keep_traces=True)
    (alone,) = simulate([healthy], keep_traces=True)
    assert not bad.stable and good.stable
    k = int(round(bad.diverged_at_s / H_S))
    tr = bad.traces
    np.testing.assert_array_equal(tr.qd[k + 1:], 0.0)
    np.testing.assert_array_equal(tr.q[k + 1:], np.broadcast_to(tr.q[k + 1], tr.q[k + 1:].shape))
    np.testing.assert_array_equal(tr.torque_measured_nm[k + 1:], 0.0)
    assert good.metrics == alone.metrics and good.traces.q.tobytes() == alone.traces.q.tobytes()


# --- control_substeps ---------------------------------------------------------------------------------


@pytest.mark.parametrize("sensors", [SensorSettings(), SensorSettings(torque_bias_nm=1e-3)], ids=["ideal", "chain"])
def test_control_substeps_hold_the_command_and_difference_over_the_period(monkeypatch, sensors):
    """control_substeps = 5 at h = 1 ms: the controller is called n_steps/5 times with a 5 ms timestep, the
    applied current is constant over each block of 5 steps, and at call j it sees q(t_5j), q̇(t_5j), the
    acceleration (q̇(t_5j) − q̇(t_5(j−1)))/(5 h) and the torque read in step 5j − 1 (the ideal loop and the
    sensor chain alike)."""
    m = 5
    cls = CONTROLLERS.get("pid")
    calls, periods = [], []
    original = cls.currents

    def currents(self, meas, ref):
        calls.append(Measurement(*(np.array(getattr(meas, f.name))[0] for f in dataclasses.fields(Measurement))))
        periods.append(self.h)
        return original(self, meas, ref)

    monkeypatch.setattr(cls, "currents", currents)
    scenario = Scenario(controller=PIDGains(), disturbances=(ConstantTorque(torque_nm=(1.0, 1.0)),), sensors=sensors,
                        simulation=_settings(0.5, m))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    tr, n_steps = result.traces, scenario.simulation.n_steps
    assert len(calls) == n_steps // m == 100
    assert set(periods) == {m * H_S}
    blocks = tr.current_a.reshape(-1, m, 2)
    np.testing.assert_array_equal(blocks, np.broadcast_to(blocks[:, :1], blocks.shape))
    assert np.abs(np.diff(blocks[:, 0], axis=0)).min() > 0  # a new command every block
    j = np.arange(len(calls))
    seen = {f: np.array([getattr(c, f) for c in calls]) for f in ("q", "qd", "qdd", "torque")}
    assert seen["q"].tobytes() == tr.q[m * j].tobytes() and seen["qd"].tobytes() == tr.qd[m * j].tobytes()
    np.testing.assert_allclose(seen["qdd"][1:], (tr.qd[m * j[1:]] - tr.qd[m * j[:-1]]) / (m * H_S),
                               rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(seen["qdd"][0], 0.0)
    bias = sensors.torque_bias_nm
    np.testing.assert_allclose(seen["torque"][1:], tr.torque_measured_nm[m * j[1:] - 1] + bias, rtol=1e-12, atol=1e-15)


def test_cutoffs_are_checked_against_the_control_period_s_nyquist_rate():
    """At 5 physics steps per control period (1 ms) the Nyquist rate is 100 Hz: 90 Hz is allowed, 150 Hz not."""
    Scenario(simulation=_settings(0.2, 5), sensors=SensorSettings(acceleration="lowpass", acceleration_cutoff_hz=90.0))
    for sensors in (SensorSettings(acceleration="lowpass", acceleration_cutoff_hz=150.0),
                    SensorSettings(velocity="observer", observer_bandwidth_hz=150.0),
                    SensorSettings(torque_order=1, torque_cutoff_hz=150.0)):
        with pytest.raises(ScenarioError, match="Nyquist rate 100 Hz"):
            Scenario(simulation=_settings(0.2, 5), sensors=sensors)
    with pytest.raises(ScenarioError, match="40 control periods"):
        Scenario(simulation=_settings(0.2, 5), sensors=SensorSettings(delay_periods=40))


@pytest.mark.parametrize(("given", "needs"), [
    ({"encoder_counts_per_rev": 16}, "sensors.angle = encoder"),
    ({"velocity": "difference", "velocity_noise_rad_s": 0.1}, "sensors.velocity = tachometer"),
    ({"acceleration_cutoff_hz": 20.0}, "sensors.acceleration = lowpass"),
    ({"acceleration_order": 3}, "sensors.acceleration = lowpass"),
    ({"observer_bandwidth_hz": 5.0}, "sensors.velocity or sensors.acceleration = observer"),
    ({"torque_cutoff_hz": 50.0}, "sensors.torque_order > 0"),
    ({"matched_filter": True}, "sensors.acceleration = lowpass"),
])
def test_a_sensor_setting_the_chain_does_not_use_is_refused(given, needs):
    """(Each ran with no effect, and results.json recorded it: encoder_counts_per_rev = 16 on an exact angle.)"""
    name = next(n for n in given if n not in ("velocity",))
    with pytest.raises(ScenarioError, match=f"^sensors.{name} acts only with {re.escape(needs)}: here it would have "):
        Scenario(sensors=SensorSettings(**given))


def test_sensor_settings_apply_where_their_choice_is_made_and_collapse_elsewhere(run_cli, tmp_path):
    """In a sweep over the choice, a setting applies to the scenarios that make it and is empty in the others
    (which are then one scenario); given where no scenario makes it, it is a one-line error."""
    points = build_spec(params=["sensors.angle=exact,encoder", "sensors.encoder_counts_per_rev=16,64"]).points()
    assert sorted((p["sensors.angle"], p["sensors.encoder_counts_per_rev"]) for p in points) == [
        ("encoder", 16), ("encoder", 64), ("exact", None)]
    code, _, err = run_cli(*RUN, "-p", "sensors.encoder_counts_per_rev=16", "--out", str(tmp_path / "out"))
    assert code == 2 and err == ("afc-mujoco: error: parameter 'sensors.encoder_counts_per_rev' applies only to "
                                 "scenarios with sensors.angle = encoder, and no scenario has it\n")
    code, _, err = run_cli(*RUN, "-p", "sensors.angle=encoder", "-p", "sensors.encoder_counts_per_rev=16", "--out",
                           str(tmp_path / "encoder"))
    assert code == 0, err


# --- bad values through the CLI -----------------------------------------------------------------------


RUN = ["run", "--no-record", "--duration", "0.2"]


@pytest.mark.parametrize(("params", "named"), [
    (["sensors.angle_noise_rad=-0.001"], "sensors.angle_noise_rad"),
    (["sensors.torque_noise_nm=-1"], "sensors.torque_noise_nm"),
    (["sensors.acceleration=lowpass", "sensors.acceleration_cutoff_hz=600"], "sensors.acceleration_cutoff_hz"),
    (["sensors.velocity=observer", "sensors.observer_bandwidth_hz=500"], "sensors.observer_bandwidth_hz"),
    (["control_substeps=4", "sensors.torque_order=1", "sensors.torque_cutoff_hz=200"], "sensors.torque_cutoff_hz"),
    (["sensors.encoder_counts_per_rev=0"], "sensors.encoder_counts_per_rev"),
    (["sensors.delay_periods=200"], "sensors.delay_periods"),
    (["sensors.angle=laser"], "sensors.angle"),
    (["sensors=nonsense"], "sensors"),
    (["actuator.current_limit_a=-5"], "actuator.current_limit_a"),
    (["actuator.kt_error=-1"], "actuator.kt_error"),
    (["actuator.delay_s=0.2"], "actuator.delay_s"),
])
def test_bad_settings_are_one_line_errors(run_cli, tmp_path, params, named):
    args = [*RUN, "--out", str(tmp_path)]
    for p in params:
        args += ["-p", p]
    code, _, err = run_cli(*args)
    assert code == 2, err
    message = err.strip()
    assert "\n" not in message and "Traceback" not in message
    value = next(p.split("=", 1)[1] for p in params if p.split("=", 1)[0] == named)
    assert named in message and value in message, message  # names the parameter and its bad value


def test_lab_preset_runs_from_the_cli(run_cli, tmp_path):
    """--sensors lab runs, and results.json records the lab preset's every setting."""
    code, _, err = run_cli(*RUN, "--sensors", "lab", "--out", str(tmp_path))
    assert code == 0, err
    (case,) = json.loads((tmp_path / "results.json").read_text())["cases"]
    sensors, actuator = PRESETS["lab"]
    assert case["parameters"]["sensors"] == sensors.values()
    assert case["parameters"]["actuator"] == actuator.values()
    assert case["peak_current_a"] <= actuator.current_limit_a
