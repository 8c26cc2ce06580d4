"""The measurement chain of a batch: what its controllers measure at each control instant.

`SensorChain.measure` takes the true signals of control instant j (angle, velocity, the
velocity difference over the last period, the joint-torque sensor's reading) and writes the
measured ones into its buffers `q`, `qd`, `qdd`, `torque` (n, joints), which the controllers'
`Measurement`s view. Per arm, as its `SensorSettings` say; noise comes from each arm's own
generator (`numpy.random.PCG64(seed)`), drawn in blocks, so an arm's numbers do not depend on the
batch it runs in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from afc_mujoco.kernel.law import law, primitive
from afc_mujoco.sensors.filters import AlphaBetaGamma, LowpassCascade, alpha_beta_gamma, lowpass_cascade, lowpass_gain
from afc_mujoco.sensors.settings import SensorSettings

NOISE_BLOCK = 1024  # control instants of noise drawn at once per arm


class _Noise:
    """Standard normal samples (n, 3, joints) per control instant: angle, velocity, torque (`row` the next)."""

    def __init__(self, seeds: Sequence[int], n_joints: int) -> None:
        self.generators = [np.random.Generator(np.random.PCG64(seed)) for seed in seeds]
        self.block = np.zeros((len(seeds), NOISE_BLOCK, 3, n_joints))
        self.row = np.full(1, NOISE_BLOCK, dtype=np.int64)

    def refill(self) -> None:
        """The next block of samples, when the last one is used up."""
        if self.row[0] == NOISE_BLOCK:
            for arm, generator in enumerate(self.generators):
                self.block[arm] = generator.standard_normal((NOISE_BLOCK, 3, self.block.shape[-1]))
            self.row[0] = 0


def _column(settings: Sequence[SensorSettings], field: str) -> np.ndarray:
    return np.array([[float(getattr(s, field))] for s in settings])  # (n, 1)


def _mask(column: np.ndarray, full: np.ndarray) -> tuple[np.ndarray, bool]:
    """An (n, 1) arm mask as an (n, joints) one, and whether any arm is in it."""
    return column & full, bool(column.any())


class SensorChain:
    """Measured angle, velocity, acceleration and torque of n arms (see the module docstring)."""

    def __init__(self, settings: Sequence[SensorSettings], n_joints: int, period_s: float, q0: np.ndarray,
                 qd0: np.ndarray) -> None:
        n = len(settings)
        self.period = period_s
        shape = (n, n_joints)
        self.q, self.qd, self.qdd, self.torque = (np.zeros(shape) for _ in range(4))  # what controllers see
        self.resolution = np.array([[2.0 * math.pi / s.encoder_counts_per_rev if s.angle == "encoder" else 0.0]
                                    for s in settings])
        self.encoder = self.resolution > 0.0
        self.angle_noise, self.angle_bias = _column(settings, "angle_noise_rad"), _column(settings, "angle_bias_rad")
        self.velocity_noise = _column(settings, "velocity_noise_rad_s")
        self.torque_noise, self.torque_bias = _column(settings, "torque_noise_nm"), _column(settings, "torque_bias_nm")
        self.noise = _Noise([s.seed for s in settings], n_joints) if any(s.noisy for s in settings) else None
        bandwidth = np.array([s.observer_bandwidth_hz for s in settings])
        uses_observer = any("observer" in (s.velocity, s.acceleration) for s in settings)
        # started one period before instant 0 (as last_angle): its first prediction is the state at instant 0
        self.observer = AlphaBetaGamma(bandwidth, period_s, q0 - period_s * qd0, qd0) if uses_observer else None
        self.acceleration_filter = LowpassCascade(
            lowpass_gain(np.array([s.acceleration_cutoff_hz for s in settings]), period_s),
            np.array([s.acceleration_order if s.acceleration == "lowpass" else 0 for s in settings]), n_joints)
        self.torque_filter = LowpassCascade(
            lowpass_gain(np.array([s.torque_cutoff_hz for s in settings]), period_s),
            np.array([s.torque_order for s in settings]), n_joints)
        self.matched_filter = LowpassCascade(
            lowpass_gain(np.array([s.acceleration_cutoff_hz for s in settings]), period_s),
            np.array([s.acceleration_order if s.acceleration == "lowpass" and s.matched_filter else 0
                      for s in settings]), n_joints)
        self.angle, self.velocity, self.difference, self.sensor = (np.zeros(shape) for _ in range(4))
        # The truth of each instant, for recordings: Δq̇/T of the true velocity and the sensor's true reading.
        self.true_qdd, self.true_torque, self.last_true_qd = np.zeros(shape), np.zeros(shape), qd0.copy()
        self.last_angle = q0 - period_s * qd0  # so that the first differenced velocity is about qd0
        self.last_velocity = qd0.copy()
        depth = max(s.delay_periods for s in settings) + 1
        self.delays = np.array([s.delay_periods for s in settings])
        self.history = np.zeros((depth, 4, *shape))  # ring of (angle, velocity, acceleration, torque)
        self.started = np.zeros(1, dtype=bool)
        full = np.ones(shape, dtype=bool)
        velocity_mode = np.array([[s.velocity] for s in settings])
        acceleration_mode = np.array([[s.acceleration] for s in settings])
        observer = self.observer or AlphaBetaGamma(bandwidth, period_s, q0, qd0)  # unused without "observer"
        noise = self.noise
        self.arguments = (
            period_s, self.true_qdd, self.last_true_qd, self.true_torque,
            noise is not None, noise.block if noise is not None else np.zeros((n, 1, 3, n_joints)),
            noise.row if noise is not None else np.zeros(1, dtype=np.int64),
            self.angle, self.angle_bias, self.angle_noise, bool(self.encoder.any()), self.encoder & full,
            self.resolution, np.where(self.encoder, self.resolution, 1.0),
            self.observer is not None, observer.arguments,
            *_mask(velocity_mode == "tachometer", full), *_mask(velocity_mode == "difference", full),
            *_mask(velocity_mode == "observer", full),
            self.velocity, self.velocity_noise, self.last_angle, self.difference, self.last_velocity, self.started,
            *_mask(acceleration_mode == "observer", full),
            self.acceleration_filter.arguments, self.sensor, self.torque_bias, self.torque_noise,
            self.torque_filter.arguments, self.matched_filter.arguments, self.history, self.delays,
            self.q, self.qd, self.qdd, self.torque)

    def measure(self, j: int, q: np.ndarray, qd: np.ndarray, torque: np.ndarray) -> None:
        """Control instant j: true angle q, velocity qd (n, joints) and the torque sensor's reading."""
        if self.noise is not None:
            self.noise.refill()
        measure(j, q, qd, torque, self.arguments)

    @property
    def noise_state(self) -> tuple[bool, np.ndarray, np.ndarray]:
        """(noisy, the block, its next row) of `needs_noise`, for the compiled loop."""
        return self.arguments[4], self.arguments[5], self.arguments[6]

    def refill(self) -> None:
        """A new block of noise if the last is used up (the generators are numpy's: Python draws them)."""
        if self.noise is not None:
            self.noise.refill()


@law
def needs_noise(noisy: bool, block: np.ndarray, row: np.ndarray) -> bool:
    """Whether the next `measure` needs a new block of noise from Python (`SensorChain.refill`)."""
    return noisy and row[0] == block.shape[1]


def _rows_of_arms_loop(history: np.ndarray, slots: np.ndarray, channel: int, out: np.ndarray) -> None:
    for arm in range(slots.size):
        out[arm] = history[slots[arm], channel, arm]


@primitive(_rows_of_arms_loop)
def rows_of_arms(history: np.ndarray, slots: np.ndarray, channel: int, out: np.ndarray) -> None:
    """out[arm] = history[slots[arm], channel, arm] for every arm (numpy: one fancy index; numba: a loop)."""
    out[...] = history[slots, channel, np.arange(len(slots))]


@law
def measure(j: int, q: np.ndarray, qd: np.ndarray, torque: np.ndarray, chain: tuple[Any, ...]) -> None:
    """The measured angle, velocity, acceleration and torque of control instant j into the chain's out_*
    (n, joints), from the truth (q, qd, the torque sensor's reading); the noise of this instant is
    noise_block's row. chain: `SensorChain.arguments` (one tuple: numba inlines calls of at most 30 arguments)."""
    (period, true_qdd, last_true_qd, true_torque, noisy, noise_block, noise_row, angle, angle_bias, angle_noise,
     any_encoder, encoder, resolution, safe_resolution, has_observer, observer, tachometer, any_tachometer,
     differencing, any_differencing, observing, any_observing, velocity, velocity_noise, last_angle, acceleration,
     last_velocity, started, observed_acceleration, any_observed_acceleration, acceleration_filter, sensor,
     torque_bias, torque_noise, torque_filter, matched_filter, history, delays, out_q, out_qd, out_qdd,
     out_torque) = chain
    np.subtract(qd, last_true_qd, true_qdd)
    np.divide(true_qdd, period, true_qdd)
    if j == 0:
        true_qdd[:, :] = 0.0
    last_true_qd[:, :] = qd
    true_torque[:, :] = torque
    noise = noise_block[:, noise_row[0]]  # (n, 3, joints); all zeros and never used without noise
    if noisy:
        noise_row[0] += 1
    np.add(q, angle_bias, angle)
    if noisy:
        np.add(angle, angle_noise * noise[:, 0], angle)
    if any_encoder:
        angle[:, :] = np.where(encoder, np.round(angle / safe_resolution) * resolution, angle)
    if has_observer:
        alpha_beta_gamma(angle, observer)
    if any_tachometer:
        if noisy:
            velocity[:, :] = np.where(tachometer, qd + velocity_noise * noise[:, 1], velocity)
        else:
            velocity[:, :] = np.where(tachometer, qd, velocity)
    if any_differencing:
        velocity[:, :] = np.where(differencing, (angle - last_angle) / period, velocity)
    if any_observing:
        velocity[:, :] = np.where(observing, observer[5], velocity)
    last_angle[:, :] = angle
    np.subtract(velocity, last_velocity, acceleration)
    np.divide(acceleration, period, acceleration)
    if not started[0]:  # no period has ended yet: nothing to difference (as the ideal chain)
        acceleration[:, :] = 0.0
        started[0] = True
    last_velocity[:, :] = velocity
    if any_observed_acceleration:
        acceleration[:, :] = np.where(observed_acceleration, observer[6], acceleration)
    lowpass_cascade(acceleration, acceleration_filter)  # arms not on "lowpass" have no sections: unchanged
    np.add(torque, torque_bias, sensor)
    if noisy:
        np.add(sensor, torque_noise * noise[:, 2], sensor)
    lowpass_cascade(sensor, torque_filter)
    lowpass_cascade(sensor, matched_filter)
    depth = history.shape[0]
    slot = j % depth
    history[slot, 0] = angle
    history[slot, 1] = velocity
    history[slot, 2] = acceleration
    history[slot, 3] = sensor
    late = np.maximum(j - delays, 0) % depth  # (n,) the slot each arm reads
    rows_of_arms(history, late, 0, out_q)
    rows_of_arms(history, late, 1, out_qd)
    rows_of_arms(history, late, 2, out_qdd)
    rows_of_arms(history, late, 3, out_torque)
