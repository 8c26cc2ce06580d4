"""The linearised AFC loop with the sensor chain's linear parts predicts where full runs go unstable."""

from __future__ import annotations

import numpy as np
import pytest

from afc_mujoco.arms.path import CirclePath
from afc_mujoco.controllers import AFCGains
from afc_mujoco.paper.bench import field_scenarios
from afc_mujoco.sim.analysis import LoopSensors, afc_loop_map, afc_loop_matrix, critical_c, path_inertia
from afc_mujoco.sim.simulation import simulate

GRID_STEP = 0.05  # the c grid of a sweep: the prediction must fall within one step of the observed limit


def test_without_sensors_the_map_is_the_six_by_six_loop() -> None:
    h = path_inertia(CirclePath(), samples=8)
    for pose in h:
        loop = afc_loop_map(pose, AFCGains(), 0.001, LoopSensors())
        np.testing.assert_allclose(loop[:6, :6], afc_loop_matrix(pose, AFCGains(), 0.001), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(loop[:6, 6:], 0.0)  # x_{k−1} and the last velocity play no part


def test_a_delay_lowers_the_limit_and_matched_filters_raise_it() -> None:
    h = path_inertia(CirclePath(), samples=60)
    ideal = critical_c(h, AFCGains(), 0.001, tolerance=1e-3)
    delayed = [critical_c(h, AFCGains(), 0.001, tolerance=1e-3, sensors=LoopSensors(delay_periods=d)) for d in (1, 2)]
    matched = critical_c(h, AFCGains(), 0.001, tolerance=1e-3, sensors=LoopSensors(
        acceleration_sections=2, acceleration_cutoff_hz=100.0, torque_sections=2, torque_cutoff_hz=100.0))
    unmatched = critical_c(h, AFCGains(), 0.001, tolerance=1e-3, sensors=LoopSensors(
        acceleration_sections=2, acceleration_cutoff_hz=100.0))
    assert ideal > delayed[0] > delayed[1]
    assert matched > ideal > unmatched


@pytest.mark.parametrize(("loop", "params"), [
    (LoopSensors(delay_periods=1), ["sensors.delay_periods=1"]),
    (LoopSensors(delay_periods=2), ["sensors.delay_periods=2"]),
    (LoopSensors(differenced_velocity=True), ["sensors.velocity=difference"]),
    (LoopSensors(torque_sections=1, torque_cutoff_hz=200.0), ["sensors.torque_order=1", "sensors.torque_cutoff_hz=200"]),
])
def test_predicted_limit_separates_stable_from_unstable_runs(loop: LoopSensors, params: list[str]) -> None:
    """Full nonlinear runs under the paper's constant torque, one grid step below and above the prediction."""
    c_star = critical_c(path_inertia(CirclePath(), samples=120), AFCGains(), 0.001, tolerance=1e-3, sensors=loop)
    below, above = round(c_star - GRID_STEP, 3), round(c_star + GRID_STEP, 3)
    low, high = simulate(field_scenarios("afc", "torque", [*params, f"afc.c={below},{above}", "duration_s=5"]))
    assert low.stable, (c_star, below)
    assert not high.stable, (c_star, above)


def test_critical_c_on_the_command_line_models_the_sensors_delay_and_filters(run_cli) -> None:
    code, out, err = run_cli("critical-c", "-p", "sensors.delay_periods=2")
    assert code == 0, err
    assert "with the sensors' delay of 2 periods is stable for c < 0.742" in out.replace("\n", " ")
    code, out, _ = run_cli("critical-c", "-p", "sensors=lab")
    text = out.replace("\n", " ")
    assert code == 0 and "stable for c < 0.220" in text  # README, 'Does AFC survive real sensors?'
    assert run_cli("critical-c", "--sensors", "lab")[1] == out  # as run and bench take it (it was "No such option")
    assert "left out of the linearised loop (not linear): sensors.angle=encoder" in text and "actuator.kt_error=-0.1" in text


def test_critical_c_with_no_stable_c_says_so(run_cli) -> None:
    """(With 4 periods of delay it said "stable for c < 0.001", the bisection's resolution, where the README's table and
    full runs say no c > 0 is stable: a range a user would pick c from, and diverge.) On one line, also in a pipe."""
    code, out, err = run_cli("critical-c", "-p", "sensors.delay_periods=4", "--samples", "24")
    assert code == 0 and "delay of 4 periods is stable for no c above 0.001 by the linearised loop" in out, out + err
    assert len(out.splitlines()) == 1


@pytest.mark.parametrize("given", ["afc.c=0.5", "c=0.5", "controller=pd", "pd.kd=5", "actuator.current_lag_s=0.001",
                                   "sensors.torque_noise_nm=0.1", "torque.torque_nm=5", "duration_s=3"])
def test_critical_c_refuses_a_parameter_its_loop_does_not_model(run_cli, given: str) -> None:
    code, _, err = run_cli("critical-c", "-p", given)
    assert code == 2 and len(err.splitlines()) == 1
    assert f"'{given.split('=')[0]}' is not part of the linearised loop critical-c analyses" in err
