"""The track error of a batch, step by step, and its sums: fast, and bit for bit the plain formulas."""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.kernel.law import law
from afc_mujoco.kernel.mujoco_c import mj_kinematics
from afc_mujoco.kernel.steps import cos_sin, take_rows
from afc_mujoco.sim.metrics import ErrorAccumulator


class TrackError:
    """Track error |p_desired − p(q)| (n,) [m] of a batch, with p(q) as `TwoLinkKinematics.end_point`.

    The same floating-point operations in the same order as the kinematics and the error formula,
    so the same bits; arm-major (2, n) buffers keep every numpy call on contiguous memory.
    """

    def __init__(self, kinematics: TwoLinkKinematics, n: int) -> None:
        self.angles = np.empty((2, n))  # rows: θ1, θ1 + θ2
        self.trig = np.empty((2, 2, n))  # [0] = l·cos, [1] = l·sin; [:, 0] of θ1 (l1), [:, 1] of θ12 (l2)
        self.offset = np.empty((2, n))  # end point, then its offset from the desired one, squared
        self.lengths = np.array([kinematics.l1, kinematics.l2])[:, None]  # (2, 1)
        self.base = np.array(kinematics.base, dtype=float)[:, None]  # (2, 1)

    def __call__(self, q: np.ndarray, desired: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Errors (n,) into out, for joint angles q (n, 2) and the desired end point (2, 1) [m]."""
        return two_link_track_error(q, desired, out, *self.arguments)

    @property
    def arguments(self) -> tuple[np.ndarray, ...]:
        """The arguments of `two_link_track_error` after q, desired and out."""
        return self.angles, self.trig, self.offset, self.lengths, self.base

    def compiled(self) -> tuple[Callable[..., np.ndarray], tuple[object, ...]]:
        """The law and its arguments after q, desired and out, for the compiled loop."""
        return two_link_track_error, self.arguments


@law
def two_link_track_error(q: np.ndarray, desired: np.ndarray, out: np.ndarray, angles: np.ndarray, trig: np.ndarray,
                         offset: np.ndarray, lengths: np.ndarray, base: np.ndarray) -> np.ndarray:
    """|p_desired − p(q)| (n,) into out for the two-link arm; buffers angles (2, n), trig (2, 2, n), offset (2, n)."""
    angles[0, :] = q[:, 0]
    np.add(q[:, 0], q[:, 1], angles[1])
    cos_sin(angles, trig[0], trig[1])
    np.multiply(trig, lengths, trig)
    np.add(base, trig[:, 0], offset)  # base + l1 (cos θ1, sin θ1)
    np.add(offset, trig[:, 1], offset)  # + l2 (cos θ12, sin θ12): the end point
    np.subtract(offset, desired, offset)
    np.multiply(offset, offset, offset)
    np.add(offset[0], offset[1], out)
    return np.sqrt(out, out)


class ErrorBlocks:
    """Track-error samples of n arms, written one row per step and summed per block of rows.

    Row 0 of each block holds the running sum, and `np.add.reduce` over axis 0 of a C-ordered
    (rows, >= 2 columns) array adds row after row, so the totals are those of adding each sample
    as it comes (`ErrorAccumulator.add`), bit for bit, at a fraction of the calls per step.
    """

    ROWS = 128

    def __init__(self, n: int) -> None:
        self.n = n
        width = max(n, 2)  # one column would make numpy sum along contiguous memory, pairwise
        self.samples = np.zeros((self.ROWS + 1, width))  # row 0: the running sum
        self.squares = np.zeros((self.ROWS + 1, width))  # row 0: the running sum of squares
        self.maximum = np.zeros(width)
        self.used = 0
        self.count = 0

    def row(self) -> np.ndarray:
        """The (n,) buffer for this step's sample."""
        return self.samples[self.used + 1, : self.n]

    def commit(self) -> None:
        """Count the row just written."""
        self.used += 1
        self.count += 1
        if self.used == self.ROWS:
            self._flush()

    def _flush(self) -> None:
        m = self.used
        if m == 0:
            return
        rows = self.samples[1 : m + 1]
        np.maximum(self.maximum, np.maximum.reduce(rows, axis=0), out=self.maximum)
        np.multiply(rows, rows, out=self.squares[1 : m + 1])
        for sums in (self.samples, self.squares):
            sums[0] = np.add.reduce(sums[: m + 1], axis=0)
        self.used = 0

    def accumulator(self) -> ErrorAccumulator:
        """The totals as an ErrorAccumulator."""
        self._flush()
        errors = ErrorAccumulator(self.n)
        errors.total[:] = self.samples[0, : self.n]
        errors.total_sq[:] = self.squares[0, : self.n]
        errors.maximum[:] = self.maximum[: self.n]
        errors.count = self.count
        return errors


class SiteTrackError:
    """Track error |p_desired − p| (n,) [m] of any arm, p from each arm's site `tip` as MuJoCo places
    it: `mj_kinematics` on the batch's MjData after the step (the next `mj_step` recomputes it anyway),
    or, where the compiled loop runs the next control instant's `mj_step1` right after the step (which
    places the sites at the new state), read from there (`placed_site_track_error`)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, tip_sites: np.ndarray) -> None:
        self.arguments = (model._address, data._address, data.site_xpos, np.asarray(tip_sites, dtype=np.int64),
                          np.empty((len(tip_sites), 3)))  # the end points, then their offsets, squared

    def __call__(self, q: np.ndarray, desired: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Errors (n,) into out at the batch's current state; desired: the end point (3,) [m]."""
        return site_track_error(q, desired, out, *self.arguments)

    def compiled(self) -> tuple[Callable[..., np.ndarray], tuple[object, ...]]:
        """The law and its arguments after q, desired and out, for the compiled loop."""
        return site_track_error, self.arguments


@law
def site_track_error(q: np.ndarray, desired: np.ndarray, out: np.ndarray, model: int, data: int,
                     site_xpos: np.ndarray, tip_sites: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """|p_desired − p| (n,) into out, p the tip sites as `mj_kinematics` places them at the batch's state."""
    mj_kinematics(model, data)
    return placed_site_track_error(q, desired, out, model, data, site_xpos, tip_sites, offset)


@law
def placed_site_track_error(q: np.ndarray, desired: np.ndarray, out: np.ndarray, model: int, data: int,
                            site_xpos: np.ndarray, tip_sites: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """`site_track_error` with the sites as MuJoCo last placed them (their kinematics already at the state)."""
    take_rows(site_xpos, tip_sites, offset)
    np.subtract(offset, desired, offset)
    np.multiply(offset, offset, offset)
    np.add(offset[:, 0], offset[:, 1], out)  # in the order np.add.reduce sums three numbers
    np.add(out, offset[:, 2], out)
    return np.sqrt(out, out)
