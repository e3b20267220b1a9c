"""Monte Carlo regret experiments (the paper's Sections V and VI), their results, and the
experiments of the paper's figures as data.

The compiled ``onlinekf._core.monte_carlo`` simulates, runs every predictor and the Kalman
filter on the same data, records the regret (eq. 4) and square loss (eq. 16) -- per step j
for f-step predictors -- and checks every argument.  This module turns settings dicts into
``PredictorSpec`` objects, reports progress between chunks of runs, and wraps the arrays in
a :class:`MonteCarloResult` with summary statistics and a text table.
"""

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
_QUANTITIES = ("regret", "square_loss")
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


class MonteCarloResult:
    """Regret and square loss of several predictors over Monte Carlo runs.

    Column ``c`` of ``regret[name]`` holds, for every run, the cumulative regret R (eq. 4)
    summed over the scored steps ``t_init[name] ... k`` with ``k = t_init[name] + c``: the
    regret after the first ``t = k + 1`` observations (the paper's ``R_t``, 1-based time).
    The warm-up steps ``k < t_init`` are not scored.  For an f-step predictor (``kind ==
    "multi_step"``) the regret is eq. (4) with ``Y_k = [y_k; ...; y_{k+f}]`` in place of
    ``y_k``: every prediction of ``y_{k+j}`` made at a time ``k >= t_init`` is scored against
    the Kalman oracle ``C A^j x^_k`` when ``y_{k+j}`` arrives; column ``c`` of
    ``regret_by_step[name][j]`` sums the step-``j`` terms of the targets ``y_{t_init + j} ...
    y_k`` (zero while ``c < j``), and ``regret[name]`` is the sum over ``j``.

    The keyword-only parameters become the attributes: ``names`` (display order);
    ``regret`` and ``square_loss`` (name -> ``(runs, n_steps - t_init)`` cumulative regret,
    eq. 4, and square loss against the Kalman prediction, eq. 16); ``t_init`` (name ->
    ``T_init``); ``n_steps``, ``runs``, ``seed``; ``settings`` (name -> the settings run
    with); ``regret_by_step`` (name -> ``(f + 1, runs, n_steps - t_init)``, f-step
    predictors only, summing to ``regret``); ``kind`` (name -> ``"one_step"``, the default,
    ``"multi_step"``, ``"input"`` or ``"aggregated"``); ``horizon`` (name -> ``f``, 0 unless
    multi_step); ``inputs`` (``"none"``, ``"open_loop"`` or ``"closed_loop"``); ``excitation``
    (the input / excitation standard deviation, None without inputs).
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
            shapes = {"regret": (self.regret[n].shape, rows), "square_loss": (self.square_loss[n].shape, rows)}
            if self.kind[n] == "multi_step" or n in self.regret_by_step:
                steps = self.regret_by_step.get(n, np.zeros(0))
                shapes["regret_by_step"] = (steps.shape, (self.horizon[n] + 1, *rows))
            for label, (shape, expected) in shapes.items():
                if shape != expected:
                    raise ValueError(f"{label}[{n!r}] has shape {shape}, expected {expected}")

    def _data(self, name: str, quantity: str = "regret", step: Any = None) -> np.ndarray:
        """The (runs, columns) array of one predictor's quantity, or of its step ``step``."""
        if name not in self.t_init:
            raise ValueError(f"unknown predictor name {name!r}; known names: " + ", ".join(map(repr, self.names)))
        step = _check_quantity(quantity, step)
        if step is None:
            return self.regret[name] if quantity == "regret" else self.square_loss[name]
        if step > self.horizon[name]:
            raise ValueError(f"step must be in [0, {self.horizon[name]}] for {name!r}, got {step}")
        return self.regret_by_step[name][step] if name in self.regret_by_step else self.regret[name]

    def times(self, name: str) -> np.ndarray:
        """The time index ``k`` of each column of ``name``'s arrays, ``np.arange(t_init, n_steps)``:
        column ``c`` is the regret after ``y_0 ... y_k``.  ValueError for an unknown name."""
        self._data(name)
        return np.arange(self.t_init[name], self.n_steps)

    def mean(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """The mean over runs per column, shape ``(n_steps - t_init,)``.

        ``quantity`` is ``"regret"`` (default) or ``"square_loss"``; ``step=j`` selects the
        regret of step ``j`` of an f-step predictor (``0`` is the regret itself for the other
        kinds).  ValueError for an unknown name or quantity, or a step the predictor lacks.
        """
        data = self._data(name, quantity, step)
        return data.mean(axis=0) if data.shape[1] else np.zeros(0)

    def std(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """The sample standard deviation over runs (``ddof=1``) per column; zeros for one run.
        Arguments as in :meth:`mean`."""
        data = self._data(name, quantity, step)
        return data.std(axis=0, ddof=1) if self.runs > 1 and data.shape[1] else np.zeros(data.shape[1])

    def table(
        self, checkpoints: Iterable[int] | None = None, quantity: str = "regret", step: int | None = None
    ) -> list[tuple[int, dict[str, tuple[float, float]]]]:
        """Mean and standard deviation over runs at the checkpoints: a ``(t, {name: (mean,
        std)})`` row per checkpoint ``t`` (``1 <= t <= n_steps``; the value after ``y_0 ...
        y_{t-1}``; default :func:`default_checkpoints`).  A predictor is left out of a row when
        ``t < t_init`` (or it lacks ``step``); at ``t == t_init`` its entry is ``(0.0, 0.0)``.
        ``quantity`` and ``step`` as in :meth:`mean`."""
        step = _check_quantity(quantity, step)
        if checkpoints is None:
            points = default_checkpoints(self.n_steps)
        else:
            points = [_integer(t, "checkpoints", 1, self.n_steps) for t in checkpoints]
        rows = []
        for t in points:
            cells = {}
            for name in self.names:
                start = self.t_init[name]
                if t < start or (step is not None and step > self.horizon[name]):
                    continue
                column = self._data(name, quantity, step)[:, t - 1 - start] if t > start else np.zeros(1)
                cells[name] = (float(column.mean()), float(column.std(ddof=1)) if len(column) > 1 else 0.0)
            rows.append((t, cells))
        return rows

    def format_table(
        self, checkpoints: Iterable[int] | None = None, quantity: str = "regret", decimals: int = 1,
        step: int | None = None,
    ) -> str:
        """:meth:`table` as aligned text: a header ``t`` and the names, then one line per
        checkpoint of ``mean ± std`` cells (``decimals`` digits; ``-`` where a predictor has no
        value), right-aligned, two spaces apart, no trailing newline."""
        digits = _integer(decimals, "decimals", 0, 17)
        lines = [["t", *self.names]]
        for t, cells in self.table(checkpoints, quantity=quantity, step=step):
            lines.append([str(t)] + [f"{cells[n][0]:.{digits}f} \u00b1 {cells[n][1]:.{digits}f}" if n in cells else "-"
                                     for n in self.names])
        return align(lines)

    def __repr__(self) -> str:
        """A short description: names, sizes, seed, warm-up lengths (and the inputs)."""
        extra = "" if self.inputs == "none" else f", inputs={self.inputs!r}"
        return (f"{type(self).__name__}(names={self.names!r}, runs={self.runs}, n_steps={self.n_steps}, "
                f"seed={self.seed}, t_init={self.t_init!r}{extra})")


def _check_quantity(quantity: str, step: Any) -> int | None:
    """Check ``quantity`` ("regret" or "square_loss") and ``step`` (None or an integer >= 0 of the regret)."""
    if quantity not in _QUANTITIES:
        raise ValueError(f"quantity must be one of {', '.join(_QUANTITIES)}, got {quantity!r}")
    if step is not None and quantity != "regret":
        raise ValueError("step selects a per-step regret: quantity must be 'regret'")
    return None if step is None else _integer(step, "step", 0)


def align(lines: Sequence[Sequence[str]]) -> str:
    """Right-align columns of text cells, two spaces apart."""
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join("  ".join(cell.rjust(width) for cell, width in zip(line, widths)) for line in lines)


class StderrProgress:
    """``progress=True`` without tqdm: ``[onlinekf] runs done/total`` on stderr, rewritten in
    place with carriage returns on a terminal, otherwise one line per tenth of the runs (a
    log file or a pipe gets whole lines)."""

    def __init__(self) -> None:
        self.tty = bool(getattr(sys.stderr, "isatty", lambda: False)())
        self.tenths = -1  # the last tenth written (not on a terminal)

    def __call__(self, done: int, total: int) -> None:
        text = f"[onlinekf] runs {done}/{total}"
        if self.tty:
            sys.stderr.write("\r" + text + ("\n" if done >= total else ""))
        else:
            tenth = 10 * done // max(total, 1)
            if tenth <= self.tenths:
                return
            self.tenths = tenth
            sys.stderr.write(text + "\n")
        sys.stderr.flush()

    def abort(self) -> None:
        """End an unfinished progress line (after an error)."""
        if self.tty:
            sys.stderr.write("\n")

    def close(self) -> None:
        """Nothing to release."""


class _TqdmProgress:
    """``progress=True`` when tqdm is installed: a tqdm bar over the runs, on stderr."""

    def __init__(self, tqdm: Any) -> None:
        self.tqdm, self.bar = tqdm, None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = self.tqdm(total=total, unit="run", desc="onlinekf", file=sys.stderr)
        self.bar.update(done - self.bar.n)

    def abort(self) -> None:
        """Leave the bar where it stopped."""
        self.close()

    def close(self) -> None:
        """Close the bar."""
        if self.bar is not None:
            self.bar.close()


def _reporter(progress: ProgressArg) -> Any:
    """The object that reports progress: None, a callable's wrapper, tqdm's bar or stderr lines."""
    if not progress:
        return None
    if callable(progress):
        return progress
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return StderrProgress()
    return _TqdmProgress(tqdm)


def _system_data(system: Any) -> tuple[Any, ...]:
    """The matrices that rebuild ``system`` in another process (A, C, Q, R, B or None)."""
    if not isinstance(system, _core.LinearSystem):  # as the compiled runner says it
        raise ValueError(f"system must be an onlinekf.LinearSystem, got {type(system).__name__}")
    return (system.A, system.C, system.Q, system.R, system.B if system.q else None)


def _run_chunk(system: tuple[Any, ...], settings: Sequence[Mapping[str, Any]], n_steps: int, runs: int, seed: int,
               first_run: int, threads: int | None, signal: tuple[str, float, Any]) -> list[tuple[Any, ...]]:
    """Runs ``first_run ... first_run + runs - 1`` of a Monte Carlo experiment: the unit of work
    handed to an executor.  Arguments and results are plain Python and numpy values, so any
    executor (threads, processes, a Dask cluster) can carry them.  One tuple per predictor:
    ``(t_init, regret, square_loss, regret_by_step)``."""
    options = _core.MonteCarloOptions(n_steps, runs, seed, first_run, threads, _core.MonteCarloInputs(*signal))
    specs = [_core.PredictorSpec(**s) for s in settings]
    series = _core.monte_carlo(_core.LinearSystem(*system), specs, options)
    return [(s.t_init, s.regret, s.square_loss, list(s.regret_by_step)) for s in series]


def _spec_settings(spec: Any) -> dict[str, Any]:
    """A PredictorSpec as the keyword arguments that rebuild it."""
    return {key: getattr(getattr(spec, key), "name", getattr(spec, key)) for key in SETTINGS}


def _spec(name: str, given: Any) -> tuple[dict[str, Any], Any]:
    """One predictor of monte_carlo: (its settings as given, its PredictorSpec).

    The one place where a settings dict becomes a PredictorSpec: keys set to None take the
    default, ``horizon`` implies ``kind="multi_step"`` and belongs to that kind only."""
    if isinstance(given, _core.PredictorSpec):
        return _spec_settings(given), given
    if not isinstance(given, Mapping):
        raise ValueError(f"predictors[{name!r}] must be a settings dict or a PredictorSpec, got {type(given).__name__}")
    setting = {key: value for key, value in given.items() if value is not None}
    unknown = [key for key in setting if key not in SETTINGS]
    if unknown:
        raise ValueError(f"predictors[{name!r}]: unknown setting {unknown[0]!r} (expected {', '.join(SETTINGS)})")
    kind = setting.get("kind", "multi_step" if "horizon" in setting else "one_step")
    if (getattr(kind, "name", kind) == "multi_step") != ("horizon" in setting):
        raise ValueError(f"predictors[{name!r}]: " + ("horizon is a setting of multi_step predictors only"
                                                        if "horizon" in setting else "a multi_step predictor needs a horizon"))
    try:
        return setting, _core.PredictorSpec(**{**setting, "kind": kind})
    except (TypeError, ValueError) as error:
        raise ValueError(f"predictors[{name!r}]: {error}") from None


def monte_carlo(
    system: Any, n_steps: int, runs: int, predictors: Mapping[str, Any], seed: int = 0, threads: int | None = None,
    progress: ProgressArg = None, *, inputs: str | None = None, excitation: float = 1.0, feedback: Any = None,
    executor: Any = None, chunk_runs: int | None = None,
) -> MonteCarloResult:
    """Run a Monte Carlo regret experiment (the paper's Sections V and VI).

    Every run simulates ``system`` for ``n_steps`` steps from its own seed and scores each
    predictor, on the same data, against the Kalman filter that knows the model (with
    inputs, the filter driven by them; for f-step predictors its forecast ``C A^j x^_k``).

    Parameters
    ----------
    system : onlinekf.LinearSystem
        The simulated system, e.g. :func:`onlinekf.paper_system`.
    n_steps, runs : int
        Time steps per run (``N``) and number of runs, both >= 1.
    predictors : mapping of str to dict or PredictorSpec
        Name -> one predictor: a :class:`onlinekf.PredictorSpec`, or a dict of its arguments
        ``beta``, ``lam``, ``t_init``, ``past_horizon``, ``method`` (as in
        :class:`onlinekf.OnlinePredictor`) and ``kind``: ``"one_step"`` (the default),
        ``"multi_step"`` (:class:`onlinekf.MultiStepPredictor`; needs ``horizon``, which
        implies it), ``"input"`` (:class:`onlinekf.InputPredictor`; needs ``inputs``) or
        ``"aggregated"`` (:class:`onlinekf.AggregatedPredictor` over ``betas``, default
        ``(0.5, 1, 2, 4)``; its ``beta`` is unused).  Keys set to None take the default.  The
        names keep the mapping's order.
    seed : int, optional
        Base seed; run ``r`` uses a seed derived from ``(seed, r)``, so the results depend
        neither on ``threads`` nor on ``progress``.
    threads : int, optional
        Worker threads; None (default) uses all cores.
    progress : bool or callable, optional
        If true, the runs are done in about 20 chunks (of at least as many runs as worker
        threads), reporting after each: ``True`` shows a tqdm bar when tqdm is installed, and
        otherwise writes ``[onlinekf] runs i/n`` on stderr (rewritten in place on a terminal,
        one line per tenth of the runs otherwise); a callable is called as
        ``progress(done, total)`` (first with ``done = 0``, then as chunks finish).
    inputs : {None, "open_loop", "closed_loop"}, optional
        The runs' inputs (Section VI; the system needs ``B``): none; white ``u_k ~ N(0,
        excitation^2 I)``; or ``u_k = -L x^_k + excitation xi_k`` with ``L = feedback``, as
        :meth:`onlinekf.LinearSystem.simulate` with ``feedback``.  Not with f-step predictors.
    excitation : float, optional
        Standard deviation of the open-loop input or the closed-loop excitation (default 1).
    feedback : array_like, (q, n), optional
        The stabilising feedback gain ``L`` of ``inputs="closed_loop"``.
    executor : concurrent.futures.Executor, optional
        Runs the chunks of runs there instead of in this process: any object with
        ``submit(fn, *args)`` returning a ``concurrent.futures.Future``, e.g. a
        ``ProcessPoolExecutor`` or ``dask.distributed.Client(...).get_executor()``.  Each
        chunk is one call of the compiled runner with ``threads`` worker threads (None: every
        core of the worker); the results are bit-identical to the local run whatever the
        executor, the chunking and the number of workers.  Chunks are about 20 unless
        ``chunk_runs`` is given.
    chunk_runs : int, optional
        Runs per chunk (>= 1); by default all runs in one chunk, or about 20 chunks with
        ``progress`` or an ``executor``.

    Returns a :class:`MonteCarloResult`; raises ValueError for invalid arguments, naming
    them (bad settings, an input predictor without inputs or an f-step one with them, a
    feedback that does not stabilise).
    """
    if not isinstance(predictors, Mapping):
        raise ValueError(f"predictors must be a mapping of name -> settings, got {type(predictors).__name__}")
    for name in predictors:
        if not isinstance(name, str):
            raise ValueError(f"predictors: names must be str, got {name!r}")
    names = list(predictors)
    settings, specs = zip(*(_spec(n, predictors[n]) for n in names)) if names else ((), ())
    signal = _core.MonteCarloInputs("none" if inputs is None else inputs, excitation, feedback)
    whole = _core.MonteCarloOptions(n_steps, runs, seed, 0, threads, signal)
    if chunk_runs is not None:
        chunk_runs = _integer(chunk_runs, "chunk_runs", 1)
    if executor is not None and not callable(getattr(executor, "submit", None)):
        raise ValueError(f"executor must be a concurrent.futures.Executor (with submit), got {type(executor).__name__}")
    report = _reporter(progress)
    if chunk_runs is not None:
        size = chunk_runs
    elif report is None and executor is None:
        size = whole.runs
    else:  # About 20 chunks, but never fewer runs per chunk than worker threads.
        size = max(1, -(-whole.runs // _PROGRESS_CHUNKS), min(whole.threads or os.cpu_count() or 1, whole.runs))
    chunks = [(first, min(size, whole.runs - first)) for first in range(0, max(whole.runs, 1), max(size, 1))]
    # Every run's seed is derived from (seed, run index) in C++, so a chunk's results do not
    # depend on how the runs are split or where a chunk runs: the concatenation below is
    # bit-identical to one local call.
    parts: list[Any] = [None] * len(chunks)
    futures: dict[Any, int] = {}
    try:
        if report:
            report(0, whole.runs)
        if executor is None:
            for i, (first, count) in enumerate(chunks):
                options = _core.MonteCarloOptions(whole.n_steps, count, whole.seed, first, threads, signal)
                parts[i] = [(s.t_init, s.regret, s.square_loss, list(s.regret_by_step))
                            for s in _core.monte_carlo(system, list(specs), options)]
                if report:
                    report(first + count, whole.runs)
        else:
            plain = (_system_data(system), [_spec_settings(spec) for spec in specs], whole.n_steps)
            mode = (signal.mode.name, signal.excitation, signal.feedback if signal.mode.name == "closed_loop" else None)
            futures = {executor.submit(_run_chunk, *plain, count, whole.seed, first, threads, mode): i
                       for i, (first, count) in enumerate(chunks)}
            done = 0
            for future in concurrent.futures.as_completed(futures):
                i = futures[future]
                parts[i] = future.result()
                done += chunks[i][1]
                if report:
                    report(done, whole.runs)
    except BaseException:
        for future in futures:  # a failed chunk: do not leave the others running
            future.cancel()
        if report is not None and hasattr(report, "abort"):
            report.abort()
        raise
    finally:
        if report is not None and hasattr(report, "close"):
            report.close()
    series = dict(zip(names, zip(*parts)))  # name -> its (t_init, regret, square_loss, by step) of each chunk
    kinds = {n: s.kind.name for n, s in zip(names, specs)}
    return MonteCarloResult(
        names=names, n_steps=whole.n_steps, runs=whole.runs, seed=whole.seed, settings=dict(zip(names, settings)),
        regret={n: np.concatenate([np.asarray(c[1]) for c in series[n]]) for n in names},
        square_loss={n: np.concatenate([np.asarray(c[2]) for c in series[n]]) for n in names},
        t_init={n: series[n][0][0] for n in names},
        regret_by_step={n: np.concatenate([np.stack(c[3]) for c in series[n]], axis=1)
                        for n in names if kinds[n] == "multi_step"},
        kind=kinds, horizon={n: s.horizon if kinds[n] == "multi_step" else 0 for n, s in zip(names, specs)},
        inputs=signal.mode.name, excitation=None if signal.mode.name == "none" else signal.excitation,
    )


class Experiment(NamedTuple):
    """One Monte Carlo experiment of a figure: its title, the system (a function of
    ``onlinekf`` that returns it), the predictors (name -> settings) and the runs' inputs
    (None, ``"open_loop"``, or ``"closed_loop"`` under :func:`lqr_feedback`)."""

    title: str
    system: str
    predictors: dict[str, dict[str, Any]]
    inputs: str | None = None


#: figure-fstep's systems: name -> (function of onlinekf, description).
FSTEP_SYSTEMS = {"paper": ("paper_system", "Section V system"), "stable": ("stable_two_output_system",
                                                                          "stable two-output system")}


def figure_experiments(figure: str, beta: float = 2.0, horizon: int = 2, past_horizon: int = 4,
                       system: str = "paper") -> list[Experiment]:
    """The experiments of one of the paper's figures (figure1, figure2, figure-fstep or figure-inputs), for the options
    of its command; every predictor has T_init = 20 and lambda = 1."""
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
    """Run one :class:`Experiment` with :func:`monte_carlo` (``kwargs``: seed, threads,
    progress, excitation)."""
    system = getattr(_core, experiment.system)()
    feedback = lqr_feedback(system) if experiment.inputs == "closed_loop" else None
    return monte_carlo(system, n_steps, runs, experiment.predictors, inputs=experiment.inputs, feedback=feedback,
                       **kwargs)
