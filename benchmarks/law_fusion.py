"""What a law's chain of numpy ufuncs costs inside the compiled loop, against the same arithmetic in one loop.

The laws are numpy code: `np.multiply(a, b, out)` and the like over (arms, joints) arrays, which numba
compiles ufunc by ufunc, each a broadcasting loop nest of its own. This script times AFC's current law
(`controllers.afc.afc_current`, seven ufuncs) called from a compiled loop, as the simulation loop calls it
(inlined), against a candidate: the same operations, in the same order for every element (so the same
bits, checked), fused into one loop over (arms, joints). The candidate is not part of the package (a
second hand-written copy of a law is not allowed); it measures what generating such a loop from the law
would save. Arrays of n = 1, 16 and 256 arms, C-contiguous and strided (views every other row, as views
of MuJoCo's arrays can be); best of --repeats, interleaved.

    python benchmarks/law_fusion.py [--repeats 5] [--json benchmarks/law_fusion.json]

Needs the `fast` extra.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numba
import numpy as np

from afc_mujoco.controllers.afc import afc_current
from afc_mujoco.kernel.law import register_laws

register_laws()  # afc_current becomes callable (inlined) from compiled code


@numba.njit(inline="always")
def _fused(qdd_ref, qdd, torque, diag_h, c, kc, kt, inertia, estimate, current, scratch):  # type: ignore[no-untyped-def]
    for i in range(current.shape[0]):
        for j in range(current.shape[1]):
            n = diag_h[i, j] * c[i, j]
            inertia[i, j] = n
            scratch[i, j] = n * qdd[i, j]
            e = torque[i, j] - scratch[i, j]
            estimate[i, j] = e
            scratch[i, j] = kc[i, j] * e
            current[i, j] = (n * qdd_ref[i, j] + scratch[i, j]) / kt[i, j]
    return current


@numba.njit
def _law_calls(k, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10):  # type: ignore[no-untyped-def]
    for _ in range(k):
        afc_current(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10)


@numba.njit
def _fused_calls(k, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10):  # type: ignore[no-untyped-def]
    for _ in range(k):
        _fused(a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10)


def _arrays(n: int, strided: bool, seed: int = 0) -> list[np.ndarray]:
    """The law's seven inputs (n, 2) and four outputs."""
    rng = np.random.default_rng(seed)
    inputs = [rng.random((2 * n, 2))[::2] if strided else rng.random((n, 2)) for _ in range(7)]
    return [*inputs, *(np.zeros((n, 2)) for _ in range(4))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()
    rows = []
    for strided in (False, True):
        for n in (1, 16, 256):
            law_args, fused_args = _arrays(n, strided), _arrays(n, strided)
            _law_calls(1, *law_args)
            _fused_calls(1, *fused_args)
            if not all(np.array_equal(a, b) for a, b in zip(law_args[7:10], fused_args[7:10], strict=True)):
                raise SystemExit("the fused loop does not give the law's bits")
            calls = max(2_000_000 // n, 1000)
            best = {"law": float("inf"), "fused": float("inf")}
            for _ in range(args.repeats):
                for name, fn, arrays in (("law", _law_calls, law_args), ("fused", _fused_calls, fused_args)):
                    start = time.perf_counter()
                    fn(calls, *arrays)
                    best[name] = min(best[name], time.perf_counter() - start)
            per_call = {k: v / calls * 1e9 for k, v in best.items()}  # [ns]
            rows.append({"arms": n, "strided": strided, "ns_per_call": per_call,
                         "ns_per_arm": {k: v / n for k, v in per_call.items()},
                         "law_over_fused": best["law"] / best["fused"]})
            print(f"  {n:4d} arms, {'strided' if strided else 'contiguous':10}: law {per_call['law']:8.0f} ns per call "
                  f"({per_call['law'] / n:5.1f} per arm), fused {per_call['fused']:7.0f} ns "
                  f"({per_call['fused'] / n:4.1f} per arm): {best['law'] / best['fused']:.1f}x", flush=True)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as file:
            json.dump({"what": __doc__.split("\n", 1)[0], "law": "controllers.afc.afc_current",
                       "machine": f"{platform.machine()}, Python {platform.python_version()}, numba {numba.__version__}",
                       "repeats": args.repeats, "rows": rows}, file, indent=2)
            file.write("\n")


if __name__ == "__main__":
    main()
