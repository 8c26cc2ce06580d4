"""`afc-mujoco bench` on its defaults keeps the paper's eight cases bit for bit.

tests/golden/bench_defaults.json holds the metrics and stable flags bench gave before the
controllers and disturbances became registered parts; every refactor must reproduce them exactly
(new fields in results.json are allowed, changed numbers are not). It was re-based once, when the
reference stopped depending on the CPU's SIMD and LAPACK kernels (`afc_mujoco/arms/portable.py`):
a machine of another CPU family had given other last bits.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "golden" / "bench_defaults.json"
FIELDS = ("stable", "diverged_at_s", "mean_error_m", "rms_error_m", "max_error_m")


def test_bench_defaults_reproduce_the_golden_metrics_bit_for_bit(run_cli, tmp_path):
    code, _, err = run_cli("bench", "--no-record", "--out", str(tmp_path))
    assert code == 0, err
    cases = json.loads((tmp_path / "results.json").read_text())["cases"]
    golden = json.loads(GOLDEN.read_text())["cases"]
    assert [(c["controller"], c["disturbance"]) for c in cases] == [
        (g["controller"], g["disturbance"]) for g in golden]
    for case, expected in zip(cases, golden, strict=True):
        for field in FIELDS:
            assert case[field] == expected[field], (case["controller"], case["disturbance"], field)


# Kernels numpy and OpenBLAS would pick on other machines: numpy without its AVX-512 / AVX2 loops, and
# OpenBLAS's kernels of other CPU families (both settings are ignored where they name nothing to turn off).
OTHER_MACHINES = {
    "numpy at AVX2, OpenBLAS SkylakeX": {"NPY_DISABLE_CPU_FEATURES": "AVX512_ICL,AVX512_SPR,X86_V4",
                                         "OPENBLAS_CORETYPE": "SkylakeX"},
    "numpy at SSE4.2, OpenBLAS Prescott": {"NPY_DISABLE_CPU_FEATURES": "AVX512_ICL,AVX512_SPR,X86_V4,X86_V3",
                                           "OPENBLAS_CORETYPE": "Prescott"},
}


@pytest.mark.parametrize("machine", OTHER_MACHINES)
def test_the_golden_metrics_do_not_depend_on_the_machines_simd_kernels(tmp_path, machine):
    """The golden file holds on every x86-64 machine: bench on the numpy engine, in a process whose
    numpy and OpenBLAS use other SIMD kernels than this machine's, gives the same bits."""
    env = {**os.environ, **OTHER_MACHINES[machine], "AFC_MUJOCO_ENGINE": "numpy"}
    done = subprocess.run([sys.executable, "-m", "afc_mujoco", "bench", "--no-record", "--out", str(tmp_path)],
                          env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    cases = json.loads((tmp_path / "results.json").read_text())["cases"]
    golden = json.loads(GOLDEN.read_text())["cases"]
    assert [[c[f] for f in FIELDS] for c in cases] == [[g[f] for f in FIELDS] for g in golden]
