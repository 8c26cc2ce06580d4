"""The measurement chain against independent computations: the ideal preset is today's arm bit for bit,
the encoder's counts, noise statistics and exact biases, reproducible per-scenario noise, the low-pass
cascade against scipy.signal.lfilter, the α-β-γ observer's poles and convergence, the delay, differenced
velocity and acceleration, and the torque sensor's filter. What a controller is given is seen by a spy
on its `currents`; the true signals are the traces (at control instant j: q[j], qd[j], and the torque
sensor's reading during the step before, torque_measured_nm[j − 1])."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from afc_mujoco.controllers import CONTROLLERS, AFCGains, Measurement, PDGains, PIDGains, TDCGains
from afc_mujoco.disturbances import ConstantTorque, HarmonicForce, Spring
from afc_mujoco.sensors.chain import NOISE_BLOCK, SensorChain
from afc_mujoco.sensors.filters import AlphaBetaGamma, LowpassCascade, lowpass_gain, observer_gains
from afc_mujoco.sensors.settings import PRESETS, ActuatorSettings, SensorSettings
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

H_S = 0.001
ALL = (ConstantTorque(), Spring(), HarmonicForce())
MILD = (ConstantTorque(torque_nm=(1.0, 1.0)), Spring(), HarmonicForce())  # every controller keeps to the path
AFC = AFCGains(c=0.5)  # the paper's c = 0.8 diverges within 1 s under most single lab impairments; 0.5 does not


def _settings(duration_s: float) -> SimulationSettings:
    return SimulationSettings(timestep_s=H_S, integrator="rk4", duration_s=duration_s)


def _trace_arrays(traces) -> dict[str, np.ndarray | None]:
    return {f.name: getattr(traces, f.name) for f in dataclasses.fields(traces)}


def _assert_identical(a, b) -> None:
    """Bit for bit: flags, metrics, peak current and every trace."""
    assert (a.stable, a.diverged_at_s, a.metrics, a.peak_current_a) == (
        b.stable, b.diverged_at_s, b.metrics, b.peak_current_a)
    tb = _trace_arrays(b.traces)
    for name, value in _trace_arrays(a.traces).items():
        if value is None:
            assert tb[name] is None, name
        else:
            assert value.tobytes() == tb[name].tobytes(), name


@pytest.fixture
def spy(monkeypatch):
    """spy(controller name) -> the list of Measurements (copies) its `currents` receives, in call order."""

    def install(name: str) -> list[Measurement]:
        calls: list[Measurement] = []
        cls = CONTROLLERS.get(name)
        original = cls.currents

        def currents(self, m, ref):
            calls.append(Measurement(*(np.array(getattr(m, f.name)) for f in dataclasses.fields(Measurement))))
            return original(self, m, ref)

        monkeypatch.setattr(cls, "currents", currents)
        return calls

    return install


def _seen(calls: list[Measurement], field: str, arm: int = 0) -> np.ndarray:
    """One arm's measured `field` at every control instant (J, joints)."""
    return np.array([getattr(m, field)[arm] for m in calls])


def _true_torque(traces, n: int) -> np.ndarray:
    """The torque sensor's true reading at control instants 0 … n−1: the step before's (zero before the first)."""
    torque = np.zeros((n, 2))
    torque[1:] = traces.torque_measured_nm[: n - 1]
    return torque


# --- 1. the ideal preset is today's arm ---------------------------------------------------------------


@pytest.mark.parametrize("name", CONTROLLERS.names())
def test_ideal_settings_change_nothing(name):
    """For every registered controller under the paper's three disturbances (the torque at 1 N m): explicit
    SensorSettings() / ActuatorSettings(), the `ideal` preset, or a seed with nothing to draw give the default
    scenario's results bit for bit, alone and beside a `lab` arm of the same controller (so that the ideal arm's
    measurement does go through the sensor chain, the drive's limit and `commanded`)."""
    cls = CONTROLLERS.get(name)
    base = Scenario(controller=cls.parameters(), disturbances=MILD, simulation=_settings(0.5))
    sensors, actuator = PRESETS["ideal"]
    lab_sensors, lab_actuator = PRESETS["lab"]
    variants = [
        dataclasses.replace(base, sensors=SensorSettings(), actuator=ActuatorSettings()),
        dataclasses.replace(base, sensors=sensors, actuator=actuator),
        dataclasses.replace(base, sensors=SensorSettings(seed=987654321)),
    ]
    lab = dataclasses.replace(base, sensors=lab_sensors, actuator=lab_actuator)
    (reference,) = simulate([base], keep_traces=True)
    assert reference.stable
    for result in simulate(variants, keep_traces=True):
        _assert_identical(result, reference)
    beside_lab, lab_result = simulate([variants[0], lab], keep_traces=True)
    _assert_identical(beside_lab, reference)
    assert lab_result.traces.q.tobytes() != reference.traces.q.tobytes()  # the lab arm's chain did act


def test_ideal_settings_are_the_defaults():
    assert SensorSettings().ideal and ActuatorSettings().ideal
    assert PRESETS["ideal"] == (SensorSettings(), ActuatorSettings())
    assert Scenario().sensors == SensorSettings() and Scenario().actuator == ActuatorSettings()
    assert SensorSettings(seed=3).ideal and not SensorSettings(torque_bias_nm=1e-9).ideal
    assert not ActuatorSettings(current_limit_a=1e3).ideal


# --- 2. encoder, noise, bias --------------------------------------------------------------------------


def test_encoder_reads_whole_counts_within_half_a_count(spy):
    """A 1,000-count encoder (6.3 mrad a count): every angle the controller sees is a whole number of
    counts and within half a count of the true angle; over a path crossing many counts the rounding
    error is about uniform, mean 0 and std (2π/1000)/√12."""
    counts = 1000
    resolution = 2 * math.pi / counts
    calls = spy("pd")
    scenario = Scenario(controller=PDGains(), sensors=SensorSettings(angle="encoder", encoder_counts_per_rev=counts),
                        simulation=_settings(1.0))
    (result,) = simulate([scenario], keep_traces=True)
    assert result.stable
    seen = _seen(calls, "q")
    true = result.traces.q[: len(seen)]
    whole = np.round(seen / resolution)
    np.testing.assert_allclose(seen / resolution, whole, rtol=0, atol=1e-9)
    error = seen - true
    assert np.abs(error).max() <= resolution / 2 * (1 + 1e-9)
    assert np.abs(error).max() > 0.4 * resolution  # the rounding is seen, not an exact angle
    assert np.ptp(whole, axis=0).min() > 30  # both joints crossed many counts
    # measured: mean / resolution = -0.023, -0.004; std / (resolution/√12) = 1.011, 1.005; 69 and 49 counts crossed
    np.testing.assert_allclose(error.mean(axis=0) / resolution, 0.0, atol=0.05)
    np.testing.assert_allclose(error.std(axis=0) / (resolution / math.sqrt(12)), 1.0, atol=0.06)


NOISE = SensorSettings(angle_noise_rad=2e-3, angle_bias_rad=-1e-3, velocity_noise_rad_s=0.05,
                       torque_noise_nm=0.1, torque_bias_nm=0.3, seed=7)


def _noise_errors(calls, result) -> dict[str, np.ndarray]:
    """measured − true of each channel at every control instant (J, joints)."""
    n = len(calls)
    tr = result.traces
    return {"angle": _seen(calls, "q") - tr.q[:n], "velocity": _seen(calls, "qd") - tr.qd[:n],
            "torque": _seen(calls, "torque") - _true_torque(tr, n)}


@pytest.fixture
def noisy_pd(spy):
    calls = spy("pd")
    (result,) = simulate([Scenario(controller=PDGains(), sensors=NOISE, simulation=_settings(1.5))], keep_traces=True)
    assert result.stable
    return _noise_errors(calls, result)


@pytest.mark.parametrize(("channel", "sigma", "bias"), [
    ("angle", NOISE.angle_noise_rad, NOISE.angle_bias_rad),
    ("velocity", NOISE.velocity_noise_rad_s, 0.0),
    ("torque", NOISE.torque_noise_nm, NOISE.torque_bias_nm),
])
def test_noise_has_the_stated_bias_and_sigma(noisy_pd, channel, sigma, bias):
    """N = 1,500 instants × 2 joints = 3,000 samples of measured − true per channel: the mean is the bias
    within 4.5 standard errors (σ/√N), the std is σ within 4.5 × 1/√(2N) = 5.8 % (the sample std's
    relative spread), and the draws are white and independent across joints and channels (|r| < 4.5/√N).
    Measured (angle, velocity, torque): (mean − bias)/σ = −0.028, −0.034, 0.007 (−1.5, −1.9, 0.4 standard
    errors); std/σ = 0.984, 0.994, 0.991; |r| at most 0.053 against the limit 0.116."""
    error = noisy_pd[channel]
    samples = error.size
    assert abs(error.mean() - bias) < 4.5 * sigma / math.sqrt(samples)
    assert abs(error.std() / sigma - 1.0) < 4.5 / math.sqrt(2 * samples)
    limit = 4.5 / math.sqrt(len(error))
    assert abs(np.corrcoef(error[:-1, 0], error[1:, 0])[0, 1]) < limit  # white in time
    assert abs(np.corrcoef(error[:, 0], error[:, 1])[0, 1]) < limit  # independent joints
    for other, values in noisy_pd.items():
        if other != channel:
            assert abs(np.corrcoef(error[:, 0], values[:, 0])[0, 1]) < limit, other  # independent channels


def test_bias_alone_shifts_exactly(spy):
    """Without noise, the angle the controller sees is the true angle + bias and the torque the true reading +
    bias, bit for bit; the angle bias cancels in a differenced velocity (to the rounding of q + bias, 1e-10 rad/s)."""
    calls = spy("afc")
    sensors = SensorSettings(angle_bias_rad=0.01, torque_bias_nm=-0.25, velocity="difference")
    (result,) = simulate([Scenario(controller=AFC, sensors=sensors, simulation=_settings(0.5))],
                         keep_traces=True)
    assert result.stable
    tr, n = result.traces, len(calls)
    assert _seen(calls, "q").tobytes() == (tr.q[:n] + 0.01).tobytes()
    assert _seen(calls, "torque").tobytes() == (_true_torque(tr, n) - 0.25).tobytes()
    np.testing.assert_allclose(_seen(calls, "qd")[1:], np.diff(tr.q[:n], axis=0) / H_S, rtol=0, atol=1e-10)


# --- 3. reproducible randomness -----------------------------------------------------------------------


NOISY_AFC = Scenario(controller=AFC, disturbances=(ConstantTorque(),), simulation=_settings(1.2),
                     sensors=SensorSettings(angle="encoder", angle_noise_rad=1e-5, velocity_noise_rad_s=1e-3,
                                            torque_noise_nm=0.02, torque_order=1, acceleration="lowpass",
                                            delay_periods=1, seed=11))


def test_same_seed_gives_the_same_bytes_and_another_seed_does_not():
    """1.2 s: more than one block of NOISE_BLOCK draws, so the refill is covered too."""
    assert NOISY_AFC.simulation.n_steps > NOISE_BLOCK
    first, second = (simulate([NOISY_AFC], keep_traces=True)[0] for _ in range(2))
    assert first.stable and first.traces.current_a.tobytes() != simulate(
        [dataclasses.replace(NOISY_AFC, sensors=dataclasses.replace(NOISY_AFC.sensors, angle_noise_rad=0.0,
                                                                    velocity_noise_rad_s=0.0, torque_noise_nm=0.0))],
        keep_traces=True)[0].traces.current_a.tobytes()  # the noise does reach the loop
    _assert_identical(first, second)
    other = dataclasses.replace(NOISY_AFC, sensors=dataclasses.replace(NOISY_AFC.sensors, seed=12))
    (third,) = simulate([other], keep_traces=True)
    assert third.metrics != first.metrics
    assert np.abs(third.traces.current_a - first.traces.current_a).max() > 1e-3


def test_a_noisy_scenario_runs_the_same_in_any_batch():
    """The same numbers, bit for bit, alone and beside scenarios of other seeds, other sensor settings (more
    filter sections, longer delay, observer, encoder), other drives and other controllers, in either order."""
    (alone,) = simulate([NOISY_AFC], keep_traces=True)
    assert alone.stable
    s = NOISY_AFC.sensors
    others = [
        dataclasses.replace(NOISY_AFC, sensors=dataclasses.replace(s, seed=1, torque_order=3, acceleration_order=4,
                                                                   delay_periods=4)),
        dataclasses.replace(NOISY_AFC, controller=AFCGains(c=0.4), sensors=SensorSettings(
            velocity="observer", acceleration="observer", torque_noise_nm=1.0, seed=11)),
        Scenario(controller=PDGains(), disturbances=ALL, simulation=NOISY_AFC.simulation,
                 sensors=SensorSettings(velocity="difference", angle_noise_rad=1e-4, seed=2)),
        Scenario(controller=TDCGains(), simulation=NOISY_AFC.simulation, sensors=SensorSettings(seed=11),
                 actuator=ActuatorSettings(current_limit_a=5.0, current_lag_s=1e-3)),
        dataclasses.replace(NOISY_AFC, actuator=ActuatorSettings(kt_error=0.2)),
    ]
    for batch in ([NOISY_AFC, *others], [*reversed(others), NOISY_AFC]):
        results = simulate(batch, keep_traces=True)
        _assert_identical(results[batch.index(NOISY_AFC)], alone)


# --- 4. the low-pass cascade --------------------------------------------------------------------------


def test_lowpass_gain_is_the_exact_discretisation():
    f = np.array([1.0, 37.5, 200.0, 499.0])
    np.testing.assert_allclose(lowpass_gain(f, 1e-3), 1 - np.exp(-2 * np.pi * f * 1e-3), rtol=1e-14)


def test_lowpass_cascade_is_lfilter_applied_order_times():
    """Five arms of orders 0, 1, 2, 5, 8 and different cutoffs in one cascade: each arm's output is
    lfilter(b=[α], a=[1, −(1 − α)]) applied `order` times to its input, to 1e-12; and each arm's output
    is bit for bit what a cascade of that arm alone gives (the sections an arm does not have pass its
    input through unchanged)."""
    rng = np.random.default_rng(42)
    orders = np.array([0, 1, 2, 5, 8])
    cutoffs = np.array([100.0, 3.0, 50.0, 200.0, 450.0])
    period, n_samples, joints = 1e-3, 400, 2
    x = rng.normal(size=(n_samples, len(orders), joints)) * rng.uniform(0.1, 10.0, size=(1, len(orders), joints))
    cascade = LowpassCascade(lowpass_gain(cutoffs, period), orders, joints)
    alone = [LowpassCascade(lowpass_gain(cutoffs[[a]], period), orders[[a]], joints) for a in range(len(orders))]
    out = np.array([cascade(sample.copy()) for sample in x])
    out_alone = np.array([[alone[a](sample[[a]].copy())[0] for a in range(len(orders))] for sample in x])
    alpha = 1 - np.exp(-2 * np.pi * cutoffs * period)
    for arm, order in enumerate(orders):
        expected = x[:, arm]
        for _ in range(order):
            expected = lfilter([alpha[arm]], [1.0, -(1.0 - alpha[arm])], expected, axis=0)
        np.testing.assert_allclose(out[:, arm], expected, rtol=0, atol=1e-12, err_msg=f"order {order}")
        assert out[:, arm].tobytes() == out_alone[:, arm].tobytes(), f"arm of order {order}"
    assert out[:, 0].tobytes() == x[:, 0].tobytes()  # order 0: the input itself
    assert np.abs(out[:, 4] - x[:, 4]).max() > 0.1  # the filter did filter


# --- 5. the α-β-γ observer ----------------------------------------------------------------------------


def _observer_matrix(bandwidth_hz: float, period: float) -> np.ndarray:
    """The observer's error dynamics: column i is the state after one update from basis state e_i with z = 0."""
    columns = []
    for i in range(3):
        state = np.zeros(3)
        state[i] = 1.0
        obs = AlphaBetaGamma(np.array([bandwidth_hz]), period, np.array([[state[0]]]), np.array([[state[1]]]))
        obs.qdd[...] = state[2]
        obs(np.zeros((1, 1)))
        columns.append([obs.q[0, 0], obs.qd[0, 0], obs.qdd[0, 0]])
    return np.array(columns).T


@pytest.mark.parametrize("bandwidth_hz", [5.0, 50.0, 300.0])
def test_observer_is_critically_damped(bandwidth_hz):
    """Its error dynamics have a triple pole at θ = exp(−2π f T) (the critically damped g-h-k filter):
    the characteristic polynomial of the update matrix is (z − θ)³."""
    period = 1e-3
    theta = math.exp(-2 * math.pi * bandwidth_hz * period)
    np.testing.assert_allclose(np.poly(_observer_matrix(bandwidth_hz, period)), np.poly([theta] * 3),
                               rtol=0, atol=1e-12)
    alpha, beta, gamma = observer_gains(np.array([bandwidth_hz]), period)
    assert alpha[0] == pytest.approx(1 - theta**3, rel=1e-14)  # the angle's gain: 1 − θ³


def test_observer_tracks_constant_acceleration_with_zero_steady_state_error():
    """On noiseless z = a t²/2 + v0 t + z0 from a wrong start (0.1 rad, 1 rad/s and a off), the estimates
    converge to the true (z, ż, z̈) with no steady-state error: from errors of 0.08 rad, 4.7 rad/s, 76 rad/s²
    in the first 5 samples to rounding (below 1e-12 rad, 1e-10 rad/s, 1e-8 rad/s²; the acceleration's
    gain 2γ/T² amplifies the angle's last bit) after 40/(2π f), where θ^k poly(k) has decayed. Three arms
    of 10, 40, 160 Hz, two joints. Measured after 40/(2π f): at most 1.4e-14 rad, 2.4e-12 rad/s,
    3.4e-9 rad/s²."""
    period, n_samples = 1e-3, 3000
    bandwidth = np.array([10.0, 40.0, 160.0])
    a, v0, z0 = np.array([[2.0, -7.0]]), np.array([[0.5, 1.5]]), np.array([[0.3, -1.2]])
    obs = AlphaBetaGamma(bandwidth, period, np.broadcast_to(z0 + 0.1, (3, 2)), np.broadcast_to(v0 - 1.0, (3, 2)))
    errors = np.zeros((n_samples, 3, 3, 2))
    for j in range(n_samples):
        t = j * period
        obs(np.broadcast_to(0.5 * a * t * t + v0 * t + z0, (3, 2)))
        errors[j] = [obs.q - (0.5 * a * t * t + v0 * t + z0), obs.qd - (a * t + v0), obs.qdd - a]
    start = np.abs(errors[:5]).max(axis=(0, 3))  # (q, qd, qdd) × arm
    assert (start > 1e-3).all()
    for arm, f in enumerate(bandwidth):
        settled = int(40 / (2 * math.pi * f) / period)
        late = np.abs(errors[settled:, :, arm]).max(axis=(0, 2))  # (q, qd, qdd)
        assert (late < [1e-12, 1e-10, 1e-8]).all(), (f, late)


def test_observer_velocity_error_shrinks_with_bandwidth():
    """On a 2 Hz sine of 0.5 rad (velocity amplitude 6.3 rad/s) the steady-state RMS velocity error falls
    with the bandwidth, by more than 8 for each 4× (about 1/f²); measured over the last second of three:
    RMS 1.2e-1, 6.8e-3, 4.5e-4 rad/s at 20, 80, 320 Hz."""
    period, n_samples, omega = 1e-3, 3000, 2 * math.pi * 2.0
    bandwidth = np.array([20.0, 80.0, 320.0])
    obs = AlphaBetaGamma(bandwidth, period, np.zeros((3, 1)), np.full((3, 1), 0.5 * omega))
    err = np.zeros((n_samples, 3))
    for j in range(n_samples):
        t = j * period
        obs(np.full((3, 1), 0.5 * math.sin(omega * t)))
        err[j] = (obs.qd - 0.5 * omega * math.cos(omega * t))[:, 0]
    rms = np.sqrt((err[2000:] ** 2).mean(axis=0))
    assert (rms[:-1] / rms[1:] > 8).all(), rms
    assert rms[-1] < 2e-4 * 0.5 * omega, rms


def test_observer_starts_on_the_true_state(spy):
    """In the loop, the observer's first estimate (control instant 0, exact angle) is the true velocity and
    zero acceleration, not a one-period-late prediction; after 0.2 s it tracks the path's velocity."""
    calls = spy("pd")
    sensors = SensorSettings(velocity="observer", acceleration="observer", observer_bandwidth_hz=100.0)
    (result,) = simulate([Scenario(controller=PDGains(), sensors=sensors, simulation=_settings(0.5))],
                         keep_traces=True)
    assert result.stable
    qd, tr = _seen(calls, "qd"), result.traces
    assert np.abs(tr.qd[0]).max() > 0.5  # the path starts moving: a late start would show
    np.testing.assert_allclose(qd[0], tr.qd[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(_seen(calls, "qdd")[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(qd[200:], tr.qd[200 : len(qd)], rtol=0, atol=1e-4)


# --- 6. delay -----------------------------------------------------------------------------------------


def test_delay_shows_the_measurement_d_periods_late(spy):
    """Exact sensors, delay_periods = 3: at instant j the controller sees the true angle and velocity of
    j − 3, the acceleration Δq̇/T of the period ending at j − 3 and the torque read in the step before
    j − 3; before 3 periods it sees instant 0's (zero acceleration and torque)."""
    d = 3
    calls = spy("afc")
    scenario = Scenario(controller=AFC, sensors=SensorSettings(delay_periods=d), simulation=_settings(0.3))
    (result,) = simulate([scenario], keep_traces=True)
    tr, n = result.traces, len(calls)
    late = np.maximum(np.arange(n) - d, 0)
    qdd = np.zeros((n, 2))
    qdd[1:] = np.diff(tr.qd[:n], axis=0) / H_S
    assert _seen(calls, "q").tobytes() == tr.q[late].tobytes()
    assert _seen(calls, "qd").tobytes() == tr.qd[late].tobytes()
    np.testing.assert_allclose(_seen(calls, "qdd"), qdd[late], rtol=1e-12, atol=1e-9)
    assert _seen(calls, "torque").tobytes() == _true_torque(tr, n)[late].tobytes()
    assert np.abs(np.diff(tr.q[:n], axis=0)).min() > 0  # every instant's angle differs: a shift would show


def test_delay_of_a_full_chain_is_the_undelayed_chain_shifted(spy):
    """The lab preset's chain (encoder, low-passed acceleration, noisy filtered torque sensor; here a noisy
    tachometer and a noisy angle too) with delay 2: the controller sees at instant j exactly what a chain
    without delay, fed the same recorded true signals and the same seed, gives at j − 2."""
    d = 2
    sensors = dataclasses.replace(PRESETS["lab"][0], delay_periods=d, angle_noise_rad=1e-5, velocity="tachometer",
                                  velocity_noise_rad_s=1e-3, seed=5)
    calls = spy("pid")
    (result,) = simulate([Scenario(controller=PIDGains(), disturbances=MILD, sensors=sensors,
                                   simulation=_settings(0.4))], keep_traces=True)
    assert result.stable
    tr, n = result.traces, len(calls)
    undelayed = SensorChain([dataclasses.replace(sensors, delay_periods=0)], 2, H_S, tr.q[:1], tr.qd[:1])
    torque = _true_torque(tr, n)
    expected = {field: np.zeros((n, 2)) for field in ("q", "qd", "qdd", "torque")}
    for j in range(n):
        undelayed.measure(j, tr.q[j][None], tr.qd[j][None], torque[j][None])
        for field in expected:
            expected[field][j] = getattr(undelayed, field)[0]
    late = np.maximum(np.arange(n) - d, 0)
    for field, values in expected.items():
        assert _seen(calls, field).tobytes() == values[late].tobytes(), field


# --- 7. differenced velocity and acceleration; the filtered channels in the loop ----------------------


def test_differenced_velocity_and_acceleration(spy):
    """velocity = difference on the exact angle: q̇_j = (q_j − q_{j−1})/T of the true angles, and at j = 0
    the true velocity; the acceleration is the difference of those: (q_j − 2 q_{j−1} + q_{j−2})/T²."""
    calls = spy("pd")
    (result,) = simulate([Scenario(controller=PDGains(), sensors=SensorSettings(velocity="difference"),
                                   simulation=_settings(0.5))], keep_traces=True)
    tr, n = result.traces, len(calls)
    qd, qdd = _seen(calls, "qd"), _seen(calls, "qdd")
    q = tr.q[:n]
    np.testing.assert_allclose(qd[1:], np.diff(q, axis=0) / H_S, rtol=0, atol=1e-12)
    np.testing.assert_allclose(qd[0], tr.qd[0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(qdd[2:], np.diff(q, 2, axis=0) / H_S**2, rtol=0, atol=2e-6)
    np.testing.assert_array_equal(qdd[0], 0.0)
    assert np.abs(qd[1:] - tr.qd[1:n]).max() > 1e-4  # a differenced velocity, not the tachometer's


def test_differenced_acceleration_with_a_tachometer_is_today_s(spy):
    """acceleration = difference with a tachometer through the chain (a torque bias makes it non-ideal):
    Δq̇/T of the true velocities; and the low-pass estimator is that through `order` sections (lfilter)."""
    calls = spy("pd")
    scenarios = [Scenario(controller=PDGains(), sensors=SensorSettings(torque_bias_nm=1e-3), simulation=_settings(0.5)),
                 Scenario(controller=PDGains(kp=650.0), simulation=_settings(0.5),
                          sensors=SensorSettings(acceleration="lowpass", acceleration_cutoff_hz=60.0,
                                                 acceleration_order=3))]
    results = simulate(scenarios, keep_traces=True)
    n = len(calls)
    for arm, result in enumerate(results):
        raw = np.zeros((n, 2))
        raw[1:] = np.diff(result.traces.qd[:n], axis=0) / H_S
        seen = _seen(calls, "qdd", arm)
        if arm == 0:
            np.testing.assert_allclose(seen, raw, rtol=1e-12, atol=1e-9)
        else:
            alpha = 1 - math.exp(-2 * math.pi * 60.0 * H_S)
            expected = raw
            for _ in range(3):
                expected = lfilter([alpha], [1.0, alpha - 1.0], expected, axis=0)
            np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-9)
            assert np.abs(seen - raw).max() > 0.1


def test_torque_sensor_filter_and_bias_in_the_loop(spy):
    """torque_order = 2 at 150 Hz with a bias: the controller sees lfilter² of (true reading + bias)."""
    calls = spy("afc")
    sensors = SensorSettings(torque_bias_nm=0.2, torque_order=2, torque_cutoff_hz=150.0)
    (result,) = simulate([Scenario(controller=AFC, disturbances=(ConstantTorque(),), sensors=sensors,
                                   simulation=_settings(0.5))], keep_traces=True)
    assert result.stable
    n = len(calls)
    alpha = 1 - math.exp(-2 * math.pi * 150.0 * H_S)
    expected = _true_torque(result.traces, n) + 0.2
    for _ in range(2):
        expected = lfilter([alpha], [1.0, alpha - 1.0], expected, axis=0)
    np.testing.assert_allclose(_seen(calls, "torque"), expected, rtol=0, atol=1e-11)
