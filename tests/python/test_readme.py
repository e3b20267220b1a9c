"""The README's Python quick start runs as written and does what it says."""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys

README = pathlib.Path(__file__).resolve().parents[2] / "README.md"


def _python_block() -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(r"```python\n(.*?)```", text, re.S)
    assert match, "README.md has no ```python block"
    return match.group(1)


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
