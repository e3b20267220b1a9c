"""Monte Carlo regret experiments (Sections V and VI): the compiled ``_core.monte_carlo`` run in
chunks (locally or on an executor, with progress), its results as :class:`MonteCarloResult`,
and the experiments of the paper's figures as a table."""

from __future__ import annotations

import concurrent.futures
import numbers
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, NamedTuple, Union

import numpy as np

from . import _core

__all__ = ["Experiment", "MonteCarloResult", "StderrProgress", "default_checkpoints", "figure_experiments", "monte_carlo"]

#: What ``progress`` may be: a flag or a ``callable(done, total)``.
ProgressArg = Union[bool, Callable[[int, int], Any], None]

#: The keys of a predictor's settings dict: the arguments of :class:`onlinekf.PredictorSpec`.
SETTINGS = ("kind", "beta", "lam", "t_init", "past_horizon", "method", "horizon", "betas")
_PROGRESS_CHUNKS = 20


def _integer(value: Any, name: str, minimum: int, maximum: int | None = None) -> int:
    """``value`` as an int in ``[minimum, maximum]`` (an integral float too); ValueError otherwise."""
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and float(value).is_integer():
        if minimum <= int(value) and (maximum is None or int(value) <= maximum):
            return int(value)
    bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
    raise ValueError(f"{name} must be an integer {bounds}, got {value!r}")


def default_checkpoints(n_steps: int) -> list[int]:
    """The default table checkpoints: 50, 100, 200, 500, 1000, 2000, ... up to ``n_steps``, and ``n_steps``."""
    points = [t for decade in (10**e for e in range(1, len(str(n_steps)) + 1))
              for t in (decade * 5 // 10, decade, decade * 2) if 50 <= t <= n_steps]
    return sorted(set(points)) + ([] if n_steps in points else [n_steps])


def align(lines: Sequence[Sequence[str]]) -> str:
    """Right-align columns of text cells, two spaces apart."""
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join("  ".join(cell.rjust(width) for cell, width in zip(line, widths)) for line in lines)


class MonteCarloResult:
    """Regret and square loss of several predictors over Monte Carlo runs.

    ``regret[name]`` and ``square_loss[name]`` are ``(runs, n_steps - t_init[name])``: column
    ``c`` is the cumulative regret (eq. 4) or square loss against the Kalman prediction (eq.
    16) over the steps ``t_init ... k``, ``k = t_init + c``, i.e. the paper's ``R_t`` at ``t = k
    + 1``.  For an f-step predictor (``kind[name] == "multi_step"``, ``horizon[name] = f``)
    ``Y_k = [y_k; ...; y_{k+f}]`` replaces ``y_k`` and ``regret_by_step[name]`` (``(f + 1,
    runs, columns)``) holds the step-``j`` terms, summing to ``regret``.  Also: ``names``,
    ``t_init``, ``n_steps``, ``runs``, ``seed``, ``settings``, ``inputs``, ``excitation``.
    """

    def __init__(
        self, *, names: Sequence[str], regret: Mapping[str, np.ndarray], square_loss: Mapping[str, np.ndarray],
        t_init: Mapping[str, int], n_steps: int, runs: int, seed: int,
        settings: Mapping[str, Mapping[str, Any]] | None = None, regret_by_step: Mapping[str, np.ndarray] | None = None,
        kind: Mapping[str, str] | None = None, horizon: Mapping[str, int] | None = None,
        inputs: str = "none", excitation: float | None = None,
    ) -> None:
        self.names: list[str] = list(names)
        self.n_steps, self.runs, self.seed = int(n_steps), int(runs), int(seed)
        self.t_init: dict[str, int] = {n: int(t_init[n]) for n in self.names}
        self.regret = {n: np.asarray(regret[n], dtype=np.float64) for n in self.names}
        self.square_loss = {n: np.asarray(square_loss[n], dtype=np.float64) for n in self.names}
        self.settings: dict[str, dict[str, Any]] = {n: dict((settings or {}).get(n, {})) for n in self.names}
        self.regret_by_step = {n: np.asarray(a, dtype=np.float64) for n, a in (regret_by_step or {}).items()}
        self.kind: dict[str, str] = {n: str((kind or {}).get(n, "one_step")) for n in self.names}
        self.horizon: dict[str, int] = {n: int((horizon or {}).get(n, 0)) for n in self.names}
        self.inputs: str = inputs
        self.excitation: float | None = None if excitation is None else float(excitation)
        for n in self.names:
            rows = (self.runs, max(0, self.n_steps - self.t_init[n]))
            expected = {"regret": rows, "square_loss": rows}
            if self.kind[n] == "multi_step" or n in self.regret_by_step:
                expected["regret_by_step"] = (self.horizon[n] + 1, *rows)
            for label, shape in expected.items():
                got = getattr(self, label).get(n, np.zeros(0)).shape
                if got != shape:
                    raise ValueError(f"{label}[{n!r}] has shape {got}, expected {shape}")

    def _data(self, name: str, quantity: str = "regret", step: Any = None) -> np.ndarray:
        """The (runs, columns) array of one predictor's quantity, or of its step ``step``."""
        if not isinstance(name, str) or name not in self.t_init:
            raise ValueError(f"unknown predictor name {name!r}; known names: " + ", ".join(map(repr, self.names)))
        step = _check_quantity(quantity, step)
        if step is not None and step > self.horizon[name]:
            raise ValueError(f"step must be in [0, {self.horizon[name]}] for {name!r}, got {step}")
        if step is not None and name in self.regret_by_step:
            return self.regret_by_step[name][step]
        return self.square_loss[name] if quantity == "square_loss" else self.regret[name]

    def times(self, name: str) -> np.ndarray:
        """The time index ``k`` of each column of ``name``'s arrays, ``np.arange(t_init, n_steps)``."""
        self._data(name)
        return np.arange(self.t_init[name], self.n_steps)

    def mean(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """The mean over runs per column of ``quantity`` (``"regret"`` or ``"square_loss"``);
        ``step=j``: the regret of step ``j`` of an f-step predictor (0: the regret, other kinds)."""
        return self._data(name, quantity, step).mean(axis=0)

    def std(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """The sample standard deviation over runs (``ddof=1``; zeros for one run), as :meth:`mean`."""
        data = self._data(name, quantity, step)
        return data.std(axis=0, ddof=1) if self.runs > 1 else np.zeros(data.shape[1])

    def table(
        self, checkpoints: Iterable[int] | None = None, quantity: str = "regret", step: int | None = None
    ) -> list[tuple[int, dict[str, tuple[float, float]]]]:
        """``(t, {name: (mean, std)})`` per checkpoint ``t`` in ``[1, n_steps]`` (the value after
        ``y_0 ... y_{t-1}``; default :func:`default_checkpoints`); a predictor is left out while
        ``t < t_init`` (or without ``step``) and is ``(0.0, 0.0)`` at ``t == t_init``."""
        step = _check_quantity(quantity, step)
        points = (default_checkpoints(self.n_steps) if checkpoints is None
                  else [_integer(t, "checkpoints", 1, self.n_steps) for t in checkpoints])

        def cell(name: str, t: int) -> tuple[float, float]:
            start = self.t_init[name]
            column = self._data(name, quantity, step)[:, t - 1 - start] if t > start else np.zeros(1)
            return float(column.mean()), float(column.std(ddof=1)) if len(column) > 1 else 0.0

        shown = [n for n in self.names if step is None or step <= self.horizon[n]]  # the predictors with that step
        return [(t, {n: cell(n, t) for n in shown if t >= self.t_init[n]}) for t in points]

    def format_table(
        self, checkpoints: Iterable[int] | None = None, quantity: str = "regret", decimals: int = 1,
        step: int | None = None,
    ) -> str:
        """:meth:`table` as right-aligned text: ``t`` and the names, then ``mean ± std`` cells
        (``-`` where a predictor has no value); no trailing newline."""
        digits = _integer(decimals, "decimals", 0, 17)
        lines = [["t", *self.names]]
        for t, cells in self.table(checkpoints, quantity=quantity, step=step):
            lines.append([str(t)] + [f"{cells[n][0]:.{digits}f} \u00b1 {cells[n][1]:.{digits}f}" if n in cells else "-"
                                     for n in self.names])
        return align(lines)

    def __repr__(self) -> str:
        extra = "" if self.inputs == "none" else f", inputs={self.inputs!r}"
        return (f"{type(self).__name__}(names={self.names!r}, runs={self.runs}, n_steps={self.n_steps}, "
                f"seed={self.seed}, t_init={self.t_init!r}{extra})")


def _check_quantity(quantity: str, step: Any) -> int | None:
    """Check ``quantity`` ("regret" or "square_loss") and ``step`` (None or an integer >= 0 of the regret)."""
    if quantity not in ("regret", "square_loss"):
        raise ValueError(f"quantity must be one of regret, square_loss, got {quantity!r}")
    if step is not None and quantity != "regret":
        raise ValueError("step selects a per-step regret: quantity must be 'regret'")
    return None if step is None else _integer(step, "step", 0)


class StderrProgress:
    """``progress=True`` without tqdm: ``[onlinekf] runs done/total`` on stderr, rewritten in
    place on a terminal, otherwise one line per tenth of the runs."""

    def __init__(self) -> None:
        self.tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
        self.tenths, self.unfinished = -1, False  # the last tenth written (not on a terminal); a line left open

    def __call__(self, done: int, total: int) -> None:
        text, self.unfinished = f"[onlinekf] runs {done}/{total}", self.tty and done < total
        if self.tty:
            sys.stderr.write("\r" + text + ("" if self.unfinished else "\n"))
        elif 10 * done // max(total, 1) > self.tenths:
            self.tenths = 10 * done // max(total, 1)
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        """End the line left open on a terminal (after an error)."""
        if self.unfinished:
            sys.stderr.write("\n")


def _reporter(progress: ProgressArg, runs: int) -> tuple[Callable[[int, int], Any], Callable[[], Any]]:
    """``(report(done, total), close())`` of ``progress``: the callable, a tqdm bar, stderr lines or nothing."""
    if progress and not callable(progress):
        try:
            from tqdm.auto import tqdm
        except ImportError:
            progress = StderrProgress()
        else:
            bar = tqdm(total=runs, unit="run", desc="onlinekf", file=sys.stderr)
            return (lambda done, total: bar.update(done - bar.n)), bar.close
    return (progress or (lambda done, total: None)), getattr(progress, "close", lambda: None)


def _run_chunk(system: tuple[Any, ...], settings: Sequence[Mapping[str, Any]], n_steps: int, runs: int, seed: int,
               first_run: int, threads: int | None, signal: tuple[str, float, Any]) -> list[tuple[Any, ...]]:
    """Runs ``first_run ... first_run + runs - 1``, from plain Python and numpy values that any
    executor can carry: ``(t_init, regret, square_loss, regret_by_step)`` per predictor."""
    options = _core.MonteCarloOptions(n_steps, runs, seed, first_run, threads, _core.MonteCarloInputs(*signal))
    series = _core.monte_carlo(_core.LinearSystem(*system), [_core.PredictorSpec(**s) for s in settings], options)
    return [(s.t_init, s.regret, s.square_loss, list(s.regret_by_step)) for s in series]


def _spec(name: str, given: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """One predictor of monte_carlo: (its settings as given, all the arguments of its PredictorSpec).
    Keys set to None take the default; ``horizon`` implies ``kind="multi_step"`` and belongs to it only."""
    setting = None
    if not isinstance(given, _core.PredictorSpec):
        if not isinstance(given, Mapping):
            raise ValueError(f"predictors[{name!r}] must be a settings dict or a PredictorSpec, "
                             f"got {type(given).__name__}")
        setting = {key: value for key, value in given.items() if value is not None}
        unknown = [key for key in setting if key not in SETTINGS]
        if unknown:
            raise ValueError(f"predictors[{name!r}]: unknown setting {unknown[0]!r} (expected {', '.join(SETTINGS)})")
        kind = setting.get("kind", "multi_step" if "horizon" in setting else "one_step")
        if (getattr(kind, "name", kind) == "multi_step") != ("horizon" in setting):
            raise ValueError(f"predictors[{name!r}]: " + ("horizon is a setting of multi_step predictors only"
                             if "horizon" in setting else "a multi_step predictor needs a horizon"))
        try:
            given = _core.PredictorSpec(**{**setting, "kind": kind})
        except (TypeError, ValueError) as error:
            raise ValueError(f"predictors[{name!r}]: {error}") from None
    plain = {key: getattr(getattr(given, key), "name", getattr(given, key)) for key in SETTINGS}
    return plain if setting is None else setting, plain


def monte_carlo(
    system: Any, n_steps: int, runs: int, predictors: Mapping[str, Any], seed: int = 0, threads: int | None = None,
    progress: ProgressArg = None, *, inputs: str | None = None, excitation: float = 1.0, feedback: Any = None,
    executor: Any = None, chunk_runs: int | None = None,
) -> MonteCarloResult:
    """Run a Monte Carlo regret experiment (the paper's Sections V and VI).

    Every run simulates ``system`` for ``n_steps`` steps from a seed derived from ``(seed, run)``
    and scores each predictor on the same data against the Kalman filter.  ``predictors``: name
    -> a :class:`onlinekf.PredictorSpec` or a dict of its arguments (None: the default;
    ``horizon`` implies ``kind="multi_step"``).  ``progress``: True (a tqdm bar, or lines on
    stderr) or ``callable(done, total)``.  ``inputs``: None, ``"open_loop"`` (white, standard
    deviation ``excitation``) or ``"closed_loop"`` (``u_k = -L x^_k + excitation xi_k``, ``L =
    feedback``).  ``executor``: a ``concurrent.futures.Executor`` running chunks of
    ``chunk_runs`` runs (default about 20 chunks with progress or an executor).  The results
    are bit-identical whatever ``threads`` (None: every core), chunks and executor.
    """
    if not isinstance(predictors, Mapping) or not all(isinstance(name, str) for name in predictors):
        raise ValueError(f"predictors must be a mapping of str names -> settings, got {predictors!r:.80}")
    names = list(predictors)
    settings, specs = zip(*(_spec(n, predictors[n]) for n in names)) if names else ((), ())
    signal = _core.MonteCarloInputs("none" if inputs is None else inputs, excitation, feedback)
    whole = _core.MonteCarloOptions(n_steps, runs, seed, 0, threads, signal)
    if chunk_runs is not None:
        chunk_runs = _integer(chunk_runs, "chunk_runs", 1)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValueError(f"executor must be a concurrent.futures.Executor (with submit), got {type(executor).__name__}")
    if not isinstance(system, _core.LinearSystem):  # as the compiled runner says it, before submitting
        raise ValueError(f"system must be an onlinekf.LinearSystem, got {type(system).__name__}")
    if chunk_runs is None and (executor is not None or progress):  # ~20 chunks, each of >= one run per thread
        chunk_runs = max(1, -(-whole.runs // _PROGRESS_CHUNKS), min(whole.threads or os.cpu_count() or 1, whole.runs))
    chunk_runs = max(chunk_runs or whole.runs, 1)  # runs = 0: one empty chunk, which the compiled runner refuses
    chunks = [(first, min(chunk_runs, whole.runs - first)) for first in range(0, max(whole.runs, 1), chunk_runs)]
    # Every run's seed is derived from (seed, run index) in C++, so a chunk's results do not
    # depend on how the runs are split or where a chunk runs: the concatenation is
    # bit-identical to one local call.  Chunks are plain data, the same locally and remotely.
    plain = ((system.A, system.C, system.Q, system.R, system.B if system.q else None), list(specs), whole.n_steps)
    mode = (signal.mode.name, signal.excitation, signal.feedback if signal.feedback.size else None)
    work = [(*plain, count, whole.seed, first, threads, mode) for first, count in chunks]
    parts: list[Any] = [None] * len(chunks)
    futures: dict[Any, int] = {}
    report, close = _reporter(progress, whole.runs)
    try:
        report(0, whole.runs)
        if executor is None:
            finished: Iterable[tuple[int, Any]] = ((i, _run_chunk(*args)) for i, args in enumerate(work))
        else:
            futures = {executor.submit(_run_chunk, *args): i for i, args in enumerate(work)}
            finished = ((futures[f], f.result()) for f in concurrent.futures.as_completed(futures))
        done = 0
        for i, part in finished:
            parts[i], done = part, done + chunks[i][1]
            report(done, whole.runs)
    finally:
        for future in futures:  # after a failed chunk, do not leave the others running
            future.cancel()
        close()
    series = dict(zip(names, zip(*parts)))  # name -> its (t_init, regret, square_loss, by step) of each chunk
    kinds = {n: s["kind"] for n, s in zip(names, specs)}
    return MonteCarloResult(
        names=names, n_steps=whole.n_steps, runs=whole.runs, seed=whole.seed, settings=dict(zip(names, settings)),
        regret={n: np.concatenate([np.asarray(c[1]) for c in series[n]]) for n in names},
        square_loss={n: np.concatenate([np.asarray(c[2]) for c in series[n]]) for n in names},
        t_init={n: series[n][0][0] for n in names},
        regret_by_step={n: np.concatenate([np.stack(c[3]) for c in series[n]], axis=1)
                        for n in names if kinds[n] == "multi_step"},
        kind=kinds, horizon={n: s["horizon"] if kinds[n] == "multi_step" else 0 for n, s in zip(names, specs)},
        inputs=signal.mode.name, excitation=None if signal.mode.name == "none" else signal.excitation,
    )


class Experiment(NamedTuple):
    """One Monte Carlo experiment of a figure: title, system (the name of an ``onlinekf``
    function), predictors (name -> settings), inputs (None, ``"open_loop"``, ``"closed_loop"``)."""

    title: str
    system: str
    predictors: dict[str, dict[str, Any]]
    inputs: str | None = None


#: figure-fstep's systems: name -> (function of onlinekf, description).
FSTEP_SYSTEMS = {"paper": ("paper_system", "Section V system"),
                 "stable": ("stable_two_output_system", "stable two-output system")}


def figure_experiments(figure: str, beta: float = 2.0, horizon: int = 2, past_horizon: int = 4,
                       system: str = "paper") -> list[Experiment]:
    """The experiments of figure1, figure2, figure-fstep or figure-inputs for its command's
    options; every predictor has T_init = 20 and lambda = 1."""
    b = f"\u03b2={beta:g}"
    table = {
        "figure1": [Experiment("", "paper_system", {**{f"\u03b2={k}": {"beta": float(k)} for k in (1, 2, 3)},
                                                    "p=4": {"past_horizon": 4}})],
        "figure2": [Experiment("", "paper_system", {"\u03b2=2": {"beta": 2.0}})],
        "figure-fstep": [Experiment(FSTEP_SYSTEMS[system][1], FSTEP_SYSTEMS[system][0], {
            b: {"beta": beta, "horizon": horizon}, f"p={past_horizon}": {"past_horizon": past_horizon, "horizon": horizon}})],
        "figure-inputs": [Experiment(title, "paper_system_with_input", {
            f"inputs {b}": {"kind": "input", "beta": beta}, f"outputs only {b}": {"beta": beta}}, mode)
            for title, mode in (("open loop", "open_loop"), ("closed loop", "closed_loop"))],
    }
    return [e._replace(predictors={n: {**s, "lam": 1.0, "t_init": 20} for n, s in e.predictors.items()})
            for e in table[figure]]


def lqr_feedback(system: Any) -> np.ndarray:
    """The closed loop's gain of figure-inputs: the LQR gain of ``Q_c = I``, ``R_c = I``."""
    return _core.lqr_gain(system.A, system.B, np.eye(system.n), np.eye(system.q))


def run_experiment(experiment: Experiment, n_steps: int, runs: int, **kwargs: Any) -> MonteCarloResult:
    """Run one :class:`Experiment` with :func:`monte_carlo` (``kwargs``: seed, threads, progress, excitation)."""
    system = getattr(_core, experiment.system)()
    feedback = lqr_feedback(system) if experiment.inputs == "closed_loop" else None
    return monte_carlo(system, n_steps, runs, experiment.predictors, inputs=experiment.inputs, feedback=feedback,
                       **kwargs)
