"""monte_carlo(..., progress=True) and the CLI's progress: a tqdm bar when tqdm is installed,
otherwise lines on stderr -- rewritten in place on a terminal, one line per tenth of the runs
when stderr is a pipe or a file."""

import io
import sys

import numpy as np
import pytest

import onlinekf
from onlinekf import _experiments

SETTINGS = {"a": {"t_init": 20}}


class _Stream(io.StringIO):
    """A text stream that says whether it is a terminal."""

    def __init__(self, tty):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


@pytest.fixture
def no_tqdm(monkeypatch):
    # Make `from tqdm.auto import tqdm` fail, as without the package.
    monkeypatch.setitem(sys.modules, "tqdm", None)
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)


def _run(runs, progress, threads=1):
    return onlinekf.monte_carlo(onlinekf.paper_system(), 40, runs, SETTINGS, seed=2, threads=threads,
                                progress=progress, chunk_runs=1)


def test_piped_progress_is_one_line_per_tenth(monkeypatch, no_tqdm):
    err = _Stream(tty=False)
    monkeypatch.setattr(sys, "stderr", err)
    result = _run(40, True)
    lines = err.getvalue().split("\n")
    assert lines[-1] == ""  # ends with a newline
    lines = lines[:-1]
    assert "\r" not in err.getvalue()
    # 40 runs, one per chunk: the first line at 0, then one at each tenth (4, 8, ..., 40).
    assert lines == [f"[onlinekf] runs {d}/40" for d in range(0, 41, 4)]
    assert np.array_equal(result.regret["a"], _run(40, None).regret["a"])


def test_terminal_progress_rewrites_one_line(monkeypatch, no_tqdm):
    err = _Stream(tty=True)
    monkeypatch.setattr(sys, "stderr", err)
    _run(6, True)
    text = err.getvalue()
    assert text.endswith("\n") and text.count("\n") == 1
    assert text.rstrip("\n").split("\r")[1:] == [f"[onlinekf] runs {d}/6" for d in range(7)]


def test_tqdm_bar_when_installed(monkeypatch):
    tqdm = pytest.importorskip("tqdm")
    err = _Stream(tty=False)
    monkeypatch.setattr(sys, "stderr", err)
    _run(5, True)
    text = err.getvalue()
    assert "[onlinekf] runs" not in text  # not the plain lines ...
    assert "5/5" in text and "onlinekf" in text  # ... but tqdm's bar, finished
    assert tqdm.__name__ == "tqdm"


def test_stderr_progress_writes_a_line_only_when_a_new_tenth_is_reached(monkeypatch):
    err = _Stream(tty=False)
    monkeypatch.setattr(sys, "stderr", err)
    report = _experiments.StderrProgress()
    for done in (0, 5, 9, 10, 15, 19, 20, 99, 100, 100):  # tenths 0 0 0 1 1 1 2 9 10 10
        report(done, 100)
    assert err.getvalue().split("\n")[:-1] == [f"[onlinekf] runs {d}/100" for d in (0, 10, 20, 99, 100)]


def test_cli_progress_is_lines_when_piped(tmp_path):
    import subprocess

    out = tmp_path / "fig.png"
    proc = subprocess.run([sys.executable, "-m", "onlinekf", "figure2", "--runs", "20", "--n-steps", "60",
                           "--threads", "1", "--progress", "--out", str(out)],
                          capture_output=True, text=True, env={"MPLBACKEND": "Agg", **__import__("os").environ})
    assert proc.returncode == 0, proc.stderr
    progress = [line for line in proc.stderr.split("\n") if line.startswith("[onlinekf] runs")]
    assert progress[0] == "[onlinekf] runs 0/20" and progress[-1] == "[onlinekf] runs 20/20"
    assert "\r" not in proc.stderr
    # at most one line per tenth, plus the first
    assert 2 <= len(progress) <= 11
