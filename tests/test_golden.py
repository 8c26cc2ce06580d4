"""`afc-mujoco bench` on its defaults keeps the paper's eight cases bit for bit.

tests/golden/bench_defaults.json holds the metrics and stable flags bench gave before the
controllers and disturbances became registered parts; every refactor must reproduce them exactly
(new fields in results.json are allowed, changed numbers are not).
"""

from __future__ import annotations

import json
from pathlib import Path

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
