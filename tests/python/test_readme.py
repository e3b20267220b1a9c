"""The README's Python quick start runs as written and does what it says."""

from __future__ import annotations

import pathlib
import platform
import re
import subprocess
import sys

import numpy as np
import pytest

README = pathlib.Path(__file__).resolve().parents[2] / "README.md"


def _python_blocks() -> list[str]:
    text = README.read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks, "README.md has no ```python block"
    return blocks


def _python_block() -> str:
    return _python_blocks()[0]


def _block_with(text: str) -> str:
    """The one ```python block of the README that contains ``text``."""
    found = [b for b in _python_blocks() if text in b]
    assert len(found) == 1, f"{len(found)} README python blocks contain {text!r}"
    return found[0]


def _run_block(tmp_path, env, code):
    script = tmp_path / "block.py"
    script.write_text(code, encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env,
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_readme_python_quick_start(tmp_path, subprocess_env):
    script = tmp_path / "quick_start.py"
    script.write_text(_python_block(), encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=subprocess_env,
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    match = re.search(r"regret after 5000 steps: (-?[0-9.]+), past horizon (\d+)", proc.stdout)
    assert match, proc.stdout
    # Past horizon of the epoch containing k = 4999 with T_init = 20:
    # T = 2560, p = ceil(2 ln 2560) = 16.
    assert int(match.group(2)) == 16
    # The table has a row per checkpoint for both predictors.
    assert re.search(r"^\s*1000\s+\S+ ± \S+\s+\S+ ± \S+\s*$", proc.stdout, re.M), proc.stdout
    png = tmp_path / "regret.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_readme_section_vi_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with("step j = "))
    # One regret line per step j = 0 ... 3; later steps cost more (the text says so).
    steps = [float(v) for v in re.findall(r"^step j = \d: regret (-?[0-9.]+)$", out, re.M)]
    assert len(steps) == 4 and steps == sorted(steps), out
    # The newest lags of G_in = [.. C(A-KC)^2 B, C(A-KC) B, C B] of the paper system with
    # B = [0; 0; 1]: C B = 0, C (A-KC) B = C A B = 0, C (A-KC)^2 B = C A^2 B = 1 (K C B = 0),
    # and the learned ones printed beside them, rounded to 2 decimals.
    match = re.search(r"newest lags of G~_in \[([^\]]*)\], of G_in \[([^\]]*)\]", out)
    assert match, out
    learned, true = ([float(v) for v in g.split()] for g in match.groups())
    assert true[-3:] == [1.0, 0.0, 0.0]
    assert max(abs(a - b) for a, b in zip(learned, true)) < 0.1  # measured 0.03 (fixed seeds)
    # The closed-loop table: the input predictor's regret is far below the
    # output-only predictor's at every checkpoint from t = 200 on.
    rows = re.findall(r"^\s*(\d+)\s+(-?[0-9.]+) ± \S+\s+(-?[0-9.]+) ± \S+\s*$", out, re.M)
    assert [int(r[0]) for r in rows] == [50, 100, 200, 500, 1000], out
    assert all(float(a) < 0.2 * float(b) for t, a, b in rows if int(t) >= 200)


def test_readme_persistence_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with("bit-identical after restore"))
    assert "bit-identical after restore: True" in out, out


def test_readme_has_no_python_block_that_no_test_runs():
    # Every block is found by one of the tests of this file (by the text it contains).
    keys = ("regret after", "step j = ", "bit-identical after restore", "predict_sequence(Y)             # DataFrame",
            "onlinekf.river", "onlinekf.sktime", "p.predict(out)", "LocalCluster", "OnlinePredictorBank(", "AggregatedPredictor(1",
            '"kind": "aggregated"', "onlinekf.simd_levels()")
    for block in _python_blocks():
        assert sum(key in block for key in keys) >= 1, block[:200]


def test_readme_pandas_example(tmp_path, subprocess_env):
    pytest.importorskip("pandas")
    out = _run_block(tmp_path, subprocess_env, _block_with("predict_sequence(Y)             # DataFrame"))
    assert "DataFrame h ['north', 'south']" in out
    assert "['step', 'sensor'] (1000, 8)" in out
    assert "2024-02-11 15:00:00" in out  # the DatetimeIndex survived


def test_readme_river_example(tmp_path, subprocess_env):
    pytest.importorskip("river")
    out = _run_block(tmp_path, subprocess_env, _block_with("onlinekf.river"))
    mae = [float(v) for v in re.search(r"MAE per step: \[([^\]]*)\]", out).group(1).split(",")]
    assert len(mae) == 12 and np.mean(mae) < 0.8 * 48.9  # beats repeating the last value (README)
    assert re.search(r"next 3 months: \[\d+, \d+, \d+\]", out)


def test_readme_sktime_example(tmp_path, subprocess_env):
    pytest.importorskip("sktime")
    out = _run_block(tmp_path, subprocess_env, _block_with("onlinekf.sktime"))
    assert "132 1959-12" in out  # 120 fitted + 12 updated rows, cutoff moved
    assert "1960-01" in out


def test_readme_streaming_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with("p.predict(out)"))
    assert re.search(r"mean squared one-step error: \d+\.\d\d", out)


def test_readme_dask_example(tmp_path, subprocess_env):
    pytest.importorskip("distributed")
    out = _run_block(tmp_path, subprocess_env, _block_with("LocalCluster"))
    rows = re.findall(r"^\s*(\d+)((?:\s+-?[0-9.]+ ± [0-9.]+){3})\s*$", out, re.M)
    assert [int(t) for t, _ in rows] == [100, 1000], out
    # Fig. 1's ordering at t = 1000 (README table): beta = 1 below beta = 2 below beta = 3.
    means = [float(v) for v in re.findall(r"(-?[0-9.]+) ±", rows[1][1])]
    assert means[0] < means[1] < means[2], out


def test_readme_bank_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with("OnlinePredictorBank("))
    # beta = 2: T_init = ceil(2 beta ln(2 beta)) = ceil(4 ln 4) = 6 warm-up rows (Lemma III.1).
    assert "(1000, 500, 1) warm-up rows per stream: 6" in out, out


def test_readme_long_lived_streams_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with("AggregatedPredictor(1"))
    match = re.search(r"weights of beta = 0.5, 1, 2, 4: \[([^\]]*)\]", out)
    assert match, out
    weights = [float(v) for v in match.group(1).split()]
    assert len(weights) == 4 and abs(sum(weights) - 1) < 2e-3 and min(weights) >= 0  # a mixture (rounded)


def test_readme_aggregated_monte_carlo_example(tmp_path, subprocess_env):
    out = _run_block(tmp_path, subprocess_env, _block_with('"kind": "aggregated"'))
    header = next(line for line in out.splitlines() if line.split()[:1] == ["t"])
    assert header.split() == ["t", "aggregate", "beta=0.5", "beta=1", "beta=2", "beta=4"], out
    row = next(line for line in out.splitlines() if line.split()[:1] == ["1000"])
    means = [float(v) for v in re.findall(r"(-?[0-9.]+) ±", row)]
    assert len(means) == 5, out
    aggregate, members = means[0], sorted(means[1:])
    # The README's claim (and the aggregate's goal): within 1.1x of the best beta in
    # hindsight and below the median member, at N = 1000 for these fixed seeds.
    assert aggregate <= 1.1 * members[0], out
    assert aggregate < (members[1] + members[2]) / 2, out


def test_readme_simd_level_example(tmp_path, subprocess_env):
    env = {k: v for k, v in subprocess_env.items() if k != "ONLINEKF_SIMD"}  # the default level
    out = _run_block(tmp_path, env, _block_with("onlinekf.simd_levels()"))
    match = re.search(r"in use: (\w+) available: \[([^\]]*)\]\nforced: (\w+)", out)
    assert match, out
    levels = re.findall(r"'(\w+)'", match.group(2))
    # The README: the default is the widest level the CPU supports (the last one), and
    # forcing the narrowest takes effect.
    assert levels and match.group(1) == levels[-1] and match.group(3) == levels[0], out
    if platform.machine().lower() in ("x86_64", "amd64"):
        assert "sse2" in levels, out  # the x86-64 baseline is always there
