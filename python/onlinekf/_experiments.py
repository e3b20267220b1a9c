"""Monte Carlo regret experiments (the paper's Sections V and VI) and their results.

The heavy lifting is done by the compiled ``onlinekf._core._monte_carlo``,
which simulates the system, runs every predictor and the Kalman filter on the
same data and records the cumulative regret (eq. 4) and square loss (eq. 16)
of each predictor -- for f-step predictors also the regret of each step j.
The predictors are the one-step predictor (Algorithm 1), the f-step predictor
and the predictor with inputs (Section VI); the runs can be driven by
open-loop or closed-loop inputs.  This module validates the arguments,
optionally splits the runs into chunks to report progress, and wraps the
arrays in a :class:`MonteCarloResult` with summary statistics and a text
table.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, Union

import numpy as np

__all__ = ["MonteCarloResult", "default_checkpoints", "monte_carlo"]

#: What ``progress`` may be: a flag or a ``callable(done, total)``.
ProgressArg = Union[bool, Callable[[int, int], Any], None]

_QUANTITIES = ("regret", "square_loss")
_KINDS = ("one_step", "multi_step", "input")
_INPUT_MODES = ("none", "open_loop", "closed_loop")
_MAX_UINT64 = 2**64 - 1
_PROGRESS_CHUNKS = 20


def _as_int(value: Any, name: str, minimum: int, maximum: int | None = None) -> int:
    """Return ``value`` as an ``int`` in ``[minimum, maximum]`` or raise.

    Parameters
    ----------
    value : object
        An integer, or a float with an integral value (``1000.0``).  Booleans
        are rejected.
    name : str
        The argument name used in the error message.
    minimum : int
        Smallest accepted value.
    maximum : int, optional
        Largest accepted value.

    Returns
    -------
    int
        The validated value.

    Raises
    ------
    ValueError
        If ``value`` is not an integer or is out of range.
    """
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be an integer, got {value!r}")  # noqa: TRY004
    if isinstance(value, numbers.Integral):
        result = int(value)
    elif isinstance(value, numbers.Real):
        as_float = float(value)
        if not (math.isfinite(as_float) and as_float.is_integer()):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        result = int(as_float)
    else:
        raise ValueError(f"{name} must be an integer, got {value!r}")  # noqa: TRY004
    if result < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {result}")
    if maximum is not None and result > maximum:
        raise ValueError(f"{name} must be <= {maximum}, got {result}")
    return result


def default_checkpoints(n_steps: int) -> list[int]:
    """Return the default table checkpoints for an experiment of ``n_steps``.

    Parameters
    ----------
    n_steps : int
        Number of time steps of the experiment.

    Returns
    -------
    list of int
        50, 100, 200, 500, 1000, 2000, 5000, ... up to ``n_steps``, always
        ending with ``n_steps`` itself.
    """
    points: list[int] = []
    decade = 10
    while decade <= n_steps:
        for factor in (5, 10, 20):
            t = decade * factor // 10
            if 50 <= t <= n_steps:
                points.append(t)
        decade *= 10
    if not points or points[-1] != n_steps:
        points.append(n_steps)
    return points


class MonteCarloResult:
    """Regret and square loss of several predictors over Monte Carlo runs.

    Column ``c`` of ``regret[name]`` holds, for every run, the cumulative
    regret R (eq. 4) summed over the scored steps ``t_init[name] ... k`` with
    ``k = t_init[name] + c``; that is the regret after the first ``t = k + 1``
    observations ``y_0 ... y_k`` (the paper's ``R_t`` with its 1-based time).
    The warm-up steps ``k < t_init`` are not scored.

    For an f-step predictor (``kind == "multi_step"``) the regret is eq. (4)
    with ``Y_k = [y_k; ...; y_{k+f}]`` in place of ``y_k``: every prediction of
    ``y_{k+j}`` made at a time ``k >= t_init`` (from ``y_0 ... y_{k-1}``) is
    scored against the Kalman oracle ``C A^j x^_k`` when ``y_{k+j}`` arrives.
    Column ``c`` of ``regret_by_step[name][j]`` sums the step-``j`` terms of
    the targets ``y_{t_init + j} ... y_k`` (``k = t_init + c``; zero while
    ``c < j``), and ``regret[name]`` is the sum over ``j``.

    Parameters
    ----------
    names : sequence of str
        Predictor names, in display order (all parameters are keyword-only).
    regret : mapping of str to ndarray
        Name -> ``(runs, n_steps - t_init)`` array of cumulative regret.
    square_loss : mapping of str to ndarray
        Name -> array of the same shape with the cumulative square loss
        (eq. 16) against the Kalman filter's prediction.
    t_init : mapping of str to int
        Name -> the predictor's warm-up length ``T_init``.
    n_steps : int
        Time steps per run.
    runs : int
        Number of runs.
    seed : int
        Base seed of the experiment.
    settings : mapping of str to mapping, optional
        Name -> the predictor settings the experiment was run with.
    regret_by_step : mapping of str to ndarray, optional
        Name -> ``(f + 1, runs, n_steps - t_init)`` array of the cumulative
        regret of each step ``j`` of an f-step predictor (only those).
    kind : mapping of str to str, optional
        Name -> ``"one_step"`` (default), ``"multi_step"`` or ``"input"``.
    horizon : mapping of str to int, optional
        Name -> the future horizon ``f`` (0 for the other kinds).
    inputs : {"none", "open_loop", "closed_loop"}, optional
        How the runs' inputs were produced (default ``"none"``).
    excitation : float, optional
        Standard deviation of the open-loop input or closed-loop excitation
        (``None`` without inputs).

    Attributes
    ----------
    names : list of str
        Predictor names, in the order given.
    regret : dict of str to ndarray
        Cumulative regret per predictor, shape ``(runs, n_steps - t_init)``.
    square_loss : dict of str to ndarray
        Cumulative square loss per predictor, same shapes as ``regret``.
    t_init : dict of str to int
        Warm-up length per predictor.
    n_steps : int
        Time steps per run.
    runs : int
        Number of runs.
    seed : int
        Base seed.
    settings : dict of str to dict
        Predictor settings (empty dicts when not given).
    regret_by_step : dict of str to ndarray
        Per-step cumulative regret of the f-step predictors, shape
        ``(f + 1, runs, n_steps - t_init)``; the sum over axis 0 is
        ``regret[name]``.  Other predictors have no entry.
    kind : dict of str to str
        Predictor kind per name.
    horizon : dict of str to int
        Future horizon ``f`` per name (0 unless ``multi_step``).
    inputs : str
        ``"none"``, ``"open_loop"`` or ``"closed_loop"``.
    excitation : float or None
        Input / excitation standard deviation of the runs with inputs.
    """

    def __init__(
        self,
        *,
        names: Sequence[str],
        regret: Mapping[str, np.ndarray],
        square_loss: Mapping[str, np.ndarray],
        t_init: Mapping[str, int],
        n_steps: int,
        runs: int,
        seed: int,
        settings: Mapping[str, Mapping[str, Any]] | None = None,
        regret_by_step: Mapping[str, np.ndarray] | None = None,
        kind: Mapping[str, str] | None = None,
        horizon: Mapping[str, int] | None = None,
        inputs: str = "none",
        excitation: float | None = None,
    ) -> None:
        self.names: list[str] = list(names)
        self.n_steps: int = int(n_steps)
        self.runs: int = int(runs)
        self.seed: int = int(seed)
        self.regret: dict[str, np.ndarray] = {}
        self.square_loss: dict[str, np.ndarray] = {}
        self.t_init: dict[str, int] = {}
        self.settings: dict[str, dict[str, Any]] = {}
        self.regret_by_step: dict[str, np.ndarray] = {}
        self.kind: dict[str, str] = {}
        self.horizon: dict[str, int] = {}
        if inputs not in _INPUT_MODES:
            raise ValueError(f"inputs must be one of {', '.join(_INPUT_MODES)}, got {inputs!r}")
        self.inputs: str = inputs
        self.excitation: float | None = None if excitation is None else float(excitation)
        for name in self.names:
            start = int(t_init[name])
            columns = max(0, self.n_steps - start)
            for store, source, label in (
                (self.regret, regret, "regret"),
                (self.square_loss, square_loss, "square_loss"),
            ):
                array = np.asarray(source[name], dtype=np.float64)
                if array.shape != (self.runs, columns):
                    raise ValueError(
                        f"{label}[{name!r}] has shape {array.shape}, expected "
                        f"{(self.runs, columns)}"
                    )
                store[name] = array
            self.t_init[name] = start
            given = settings.get(name, {}) if settings is not None else {}
            self.settings[name] = dict(given)
            self.kind[name] = str(kind.get(name, "one_step")) if kind is not None else "one_step"
            if self.kind[name] not in _KINDS:
                raise ValueError(f"kind[{name!r}] must be one of {', '.join(_KINDS)}, got {self.kind[name]!r}")
            f = int(horizon.get(name, 0)) if horizon is not None else 0
            self.horizon[name] = f
            steps = regret_by_step.get(name) if regret_by_step is not None else None
            if self.kind[name] == "multi_step":
                if steps is None:
                    raise ValueError(f"regret_by_step[{name!r}] is missing for a multi_step predictor")
                steps = np.asarray(steps, dtype=np.float64)
                if steps.shape != (f + 1, self.runs, columns):
                    raise ValueError(
                        f"regret_by_step[{name!r}] has shape {steps.shape}, expected "
                        f"{(f + 1, self.runs, columns)}"
                    )
                self.regret_by_step[name] = steps
            elif steps is not None or f != 0:
                raise ValueError(f"{name!r}: only multi_step predictors have a horizon and per-step regret")

    def _check_name(self, name: str) -> None:
        if name not in self.t_init:
            raise ValueError(
                f"unknown predictor name {name!r}; known names: "
                + ", ".join(repr(n) for n in self.names)
            )

    def _has_step(self, name: str, step: int | None) -> bool:
        """Whether ``name`` has per-step data for ``step`` (None: always)."""
        return step is None or step <= self.horizon[name]

    def _data(self, name: str, quantity: str, step: int | None = None) -> np.ndarray:
        self._check_name(name)
        if quantity not in _QUANTITIES:
            raise ValueError(
                f"quantity must be one of {', '.join(_QUANTITIES)}, got {quantity!r}"
            )
        if step is not None:
            if quantity != "regret":
                raise ValueError("step selects a per-step regret: quantity must be 'regret'")
            if not self._has_step(name, step):
                raise ValueError(
                    f"step must be in [0, {self.horizon[name]}] for {name!r}, got {step}"
                )
            if name in self.regret_by_step:
                return self.regret_by_step[name][step]
            return self.regret[name]  # a one-step predictor: step 0 is all there is
        if quantity == "regret":
            return self.regret[name]
        return self.square_loss[name]

    def times(self, name: str) -> np.ndarray:
        """Return the time index ``k`` of each column of a predictor's arrays.

        Parameters
        ----------
        name : str
            Predictor name.

        Returns
        -------
        ndarray of int
            ``np.arange(t_init, n_steps)``.  Column ``c`` holds the regret
            after the observations ``y_0 ... y_k``, i.e. after ``k + 1`` steps.

        Raises
        ------
        ValueError
            If ``name`` is not one of :attr:`names`.
        """
        self._check_name(name)
        return np.arange(self.t_init[name], self.n_steps)

    def mean(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """Return the mean over runs, per column.

        Parameters
        ----------
        name : str
            Predictor name.
        quantity : {"regret", "square_loss"}, optional
            Which cumulative quantity to average (default: the regret).
        step : int, optional
            The per-step regret of step ``j = step`` of an f-step predictor
            (``regret_by_step``) instead of the sum over steps; ``0`` is the
            regret itself for the other kinds.

        Returns
        -------
        ndarray
            Shape ``(n_steps - t_init,)``.

        Raises
        ------
        ValueError
            For an unknown name or quantity, or a step the predictor lacks.
        """
        data = self._data(name, quantity, _check_step(step))
        if data.shape[1] == 0:
            return np.zeros(0)
        return data.mean(axis=0)

    def std(self, name: str, quantity: str = "regret", step: int | None = None) -> np.ndarray:
        """Return the sample standard deviation over runs, per column.

        Parameters
        ----------
        name : str
            Predictor name.
        quantity : {"regret", "square_loss"}, optional
            Which cumulative quantity (default: the regret).
        step : int, optional
            As in :meth:`mean`.

        Returns
        -------
        ndarray
            Shape ``(n_steps - t_init,)``; computed with ``ddof=1``, and all
            zeros when there is a single run.

        Raises
        ------
        ValueError
            For an unknown name or quantity, or a step the predictor lacks.
        """
        data = self._data(name, quantity, _check_step(step))
        if self.runs < 2 or data.shape[1] == 0:
            return np.zeros(data.shape[1])
        return data.std(axis=0, ddof=1)

    def table(
        self,
        checkpoints: Iterable[int] | None = None,
        quantity: str = "regret",
        step: int | None = None,
    ) -> list[tuple[int, dict[str, tuple[float, float]]]]:
        """Return mean and standard deviation over runs at checkpoints.

        Parameters
        ----------
        checkpoints : iterable of int, optional
            Times ``t`` (numbers of observations, ``1 <= t <= n_steps``); the
            value at ``t`` is the cumulative quantity after ``y_0 ... y_{t-1}``.
            Default: :func:`default_checkpoints` (50, 100, 200, 500, 1000, ...
            and ``n_steps``).
        quantity : {"regret", "square_loss"}, optional
            Which cumulative quantity (default: the regret).
        step : int, optional
            The per-step regret of step ``j = step`` (see :meth:`mean`);
            predictors without that step are left out of every row.

        Returns
        -------
        list of (int, dict)
            One ``(t, {name: (mean, std)})`` row per checkpoint.  A predictor
            is left out of a row when ``t < t_init``; at ``t == t_init``
            nothing has been scored yet and its entry is ``(0.0, 0.0)``.

        Raises
        ------
        ValueError
            For a checkpoint outside ``[1, n_steps]`` or an unknown quantity.
        """
        if quantity not in _QUANTITIES:
            raise ValueError(
                f"quantity must be one of {', '.join(_QUANTITIES)}, got {quantity!r}"
            )
        step = _check_step(step)
        if step is not None and quantity != "regret":
            raise ValueError("step selects a per-step regret: quantity must be 'regret'")
        if checkpoints is None:
            points = default_checkpoints(self.n_steps)
        else:
            points = [_as_int(t, "checkpoints", 1, self.n_steps) for t in checkpoints]
        rows: list[tuple[int, dict[str, tuple[float, float]]]] = []
        for t in points:
            cells: dict[str, tuple[float, float]] = {}
            for name in self.names:
                start = self.t_init[name]
                if t < start or not self._has_step(name, step):
                    continue
                if t == start:
                    cells[name] = (0.0, 0.0)
                    continue
                column = self._data(name, quantity, step)[:, t - 1 - start]
                mean = float(column.mean())
                std = float(column.std(ddof=1)) if self.runs > 1 else 0.0
                cells[name] = (mean, std)
            rows.append((t, cells))
        return rows

    def format_table(
        self,
        checkpoints: Iterable[int] | None = None,
        quantity: str = "regret",
        decimals: int = 1,
        step: int | None = None,
    ) -> str:
        """Return :meth:`table` as aligned text.

        Parameters
        ----------
        checkpoints : iterable of int, optional
            As in :meth:`table`.
        quantity : {"regret", "square_loss"}, optional
            As in :meth:`table`.
        decimals : int, optional
            Digits after the decimal point (default 1).
        step : int, optional
            As in :meth:`table`.

        Returns
        -------
        str
            A header line ``t`` followed by the predictor names, then one line
            per checkpoint with ``mean ± std`` cells (``-`` where a predictor
            has no value), columns right-aligned and separated by two spaces;
            no trailing newline.
        """
        digits = _as_int(decimals, "decimals", 0, 17)
        lines = [["t", *self.names]]
        for t, cells in self.table(checkpoints, quantity=quantity, step=step):
            line = [str(t)]
            for name in self.names:
                if name in cells:
                    mean, std = cells[name]
                    line.append(f"{mean:.{digits}f} \u00b1 {std:.{digits}f}")
                else:
                    line.append("-")
            lines.append(line)
        return _align(lines)

    def __repr__(self) -> str:
        """Return a short description (names, sizes, seed, warm-up lengths)."""
        extra = "" if self.inputs == "none" else f", inputs={self.inputs!r}"
        return (
            f"{type(self).__name__}(names={self.names!r}, runs={self.runs}, "
            f"n_steps={self.n_steps}, seed={self.seed}, t_init={self.t_init!r}{extra})"
        )


def _check_step(step: Any) -> int | None:
    """Validate a ``step`` argument: None or an integer >= 0."""
    if step is None:
        return None
    return _as_int(step, "step", 0)


def _align(lines: Sequence[Sequence[str]]) -> str:
    """Right-align columns of text cells, two spaces apart."""
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join(
        "  ".join(cell.rjust(width) for cell, width in zip(line, widths))
        for line in lines
    )


def _print_progress(done: int, total: int) -> None:
    """Write a ``[onlinekf] runs done/total`` progress line to stderr."""
    sys.stderr.write(f"\r[onlinekf] runs {done}/{total}")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _check_predictors(predictors: Any) -> tuple[list[str], list[dict[str, Any]]]:
    """Validate the ``predictors`` mapping; return names and settings dicts."""
    if not isinstance(predictors, Mapping):
        raise ValueError(  # noqa: TRY004
            "predictors must be a mapping of name -> settings dict, got "
            f"{type(predictors).__name__}"
        )
    if not predictors:
        raise ValueError("predictors must not be empty")
    names: list[str] = []
    settings: list[dict[str, Any]] = []
    for name, options in predictors.items():
        if not isinstance(name, str):
            raise ValueError(f"predictors: names must be str, got {name!r}")  # noqa: TRY004
        if not isinstance(options, Mapping):
            raise ValueError(  # noqa: TRY004
                f"predictors[{name!r}] must be a mapping of settings, got "
                f"{type(options).__name__}"
            )
        clean: dict[str, Any] = {}
        for key, value in options.items():
            if not isinstance(key, str):
                raise ValueError(  # noqa: TRY004
                    f"predictors[{name!r}]: setting names must be str, got {key!r}"
                )
            if value is not None:  # None means "the default"
                clean[key] = value
        names.append(name)
        settings.append(clean)
    return names, settings


def _predictor_kind(name: str, setting: Mapping[str, Any]) -> str:
    """Return a predictor's kind: ``kind``, else multi_step with a horizon."""
    kind = setting.get("kind", "multi_step" if "horizon" in setting else "one_step")
    if kind not in _KINDS:
        raise ValueError(
            f"predictors[{name!r}]: kind must be one of {', '.join(map(repr, _KINDS))}, got {kind!r}"
        )
    if kind != "multi_step" and "horizon" in setting:
        raise ValueError(f"predictors[{name!r}]: horizon is a setting of multi_step predictors only")
    return str(kind)


def _validate_predictor(
    name: str, setting: Mapping[str, Any], system: Any, inputs: str
) -> tuple[str, int]:
    """Build the predictor once so that errors name it; return (kind, f)."""
    from . import _core

    kind = _predictor_kind(name, setting)
    options = {k: v for k, v in setting.items() if k not in ("kind", "horizon")}
    if kind == "input":
        if system.q == 0:
            raise ValueError(f"predictors[{name!r}]: an input predictor needs a system with inputs (B)")
        if inputs == "none":
            raise ValueError(
                f"predictors[{name!r}]: an input predictor needs inputs='open_loop' or 'closed_loop'"
            )
    if kind == "multi_step" and inputs != "none":
        raise ValueError(
            f"predictors[{name!r}]: multi_step predictors are scored without inputs "
            "(their oracle C A^j x^_k assumes none)"
        )
    try:
        if kind == "one_step":
            _core.OnlinePredictor(system.m, **options)
        elif kind == "multi_step":
            if "horizon" not in setting:
                raise ValueError("a multi_step predictor needs a horizon")
            horizon = setting["horizon"]
            if isinstance(horizon, (bool, np.bool_)) or not isinstance(horizon, numbers.Integral):
                raise ValueError(f"horizon must be an integer >= 0, got {horizon!r}")
            _core.MultiStepPredictor(system.m, int(horizon), **options)
            return kind, int(horizon)
        else:
            _core.InputPredictor(system.m, system.q, **options)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"predictors[{name!r}]: {exc}") from None
    return kind, 0


def _check_inputs(
    system: Any, inputs: Any, excitation: Any, feedback: Any
) -> tuple[str, float, Any]:
    """Validate ``inputs``, ``excitation`` and ``feedback`` of monte_carlo."""
    mode = "none" if inputs is None else inputs
    if mode not in _INPUT_MODES:
        raise ValueError(f"inputs must be None, 'open_loop' or 'closed_loop', got {inputs!r}")
    if isinstance(excitation, (bool, np.bool_)) or not isinstance(excitation, numbers.Real):
        raise ValueError(f"excitation must be a real number >= 0, got {excitation!r}")
    sigma = float(excitation)
    if not (math.isfinite(sigma) and sigma >= 0.0):
        raise ValueError(f"excitation must be >= 0 and finite, got {excitation!r}")
    if mode != "none" and system.q == 0:
        raise ValueError(f"inputs={mode!r} needs a system with an input matrix B")
    if mode == "closed_loop":
        if feedback is None:
            raise ValueError("feedback: inputs='closed_loop' needs a feedback gain L of shape (q, n)")
    elif feedback is not None:
        raise ValueError("feedback is only used with inputs='closed_loop'")
    return mode, sigma, feedback


def monte_carlo(
    system: Any,
    n_steps: int,
    runs: int,
    predictors: Mapping[str, Mapping[str, Any]],
    seed: int = 0,
    threads: int | None = None,
    progress: ProgressArg = None,
    *,
    inputs: str | None = None,
    excitation: float = 1.0,
    feedback: Any = None,
) -> MonteCarloResult:
    """Run a Monte Carlo regret experiment (the paper's Sections V and VI).

    Every run simulates ``system`` for ``n_steps`` steps from its own seed and
    scores each predictor, on the same data, against the Kalman filter that
    knows the model (with inputs, the input-driven filter
    ``x^_{k+1} = A x^_k + B u_k + K e_k``; for f-step predictors its forecast
    ``C A^j x^_k``).

    Parameters
    ----------
    system : onlinekf.LinearSystem
        The simulated system, e.g. :func:`onlinekf.paper_system`.
    n_steps : int
        Time steps per run (``N``), >= 1.
    runs : int
        Number of independent runs, >= 1.
    predictors : mapping of str to mapping
        Name -> settings of one predictor, with any of the keys ``beta``,
        ``lam``, ``t_init``, ``past_horizon`` and ``method`` (as in
        :class:`onlinekf.OnlinePredictor`), plus ``kind``:
        ``"one_step"`` (:class:`onlinekf.OnlinePredictor`, the default),
        ``"multi_step"`` (:class:`onlinekf.MultiStepPredictor`; needs
        ``horizon``, and giving ``horizon`` implies this kind) or ``"input"``
        (:class:`onlinekf.InputPredictor`; needs ``inputs``).  Keys set to
        ``None`` take the default.  The names keep the mapping's order.
    seed : int, optional
        Base seed (default 0); run ``r`` uses a seed derived from
        ``(seed, r)``, so the results do not depend on ``threads`` or on
        ``progress``.
    threads : int, optional
        Worker threads; ``None`` (default) uses all cores.
    progress : bool or callable, optional
        If true, the runs are done in about 20 chunks (of at least as many
        runs as there are worker threads) and progress is reported after each
        one: ``True`` prints ``[onlinekf] runs i/n`` on
        stderr, a callable is called as ``progress(done, total)`` (first with
        ``done = 0``).  Chunking also lets Ctrl-C interrupt between chunks.
    inputs : {None, "open_loop", "closed_loop"}, optional
        The runs' inputs (Section VI; the system needs ``B``).  ``None``
        (default): none.  ``"open_loop"``: white ``u_k ~ N(0, excitation^2 I)``.
        ``"closed_loop"``: ``u_k = -L x^_k + excitation xi_k`` with ``L =
        feedback`` and ``x^_k`` the Kalman filter's state, as in
        :meth:`onlinekf.LinearSystem.simulate` with ``feedback``.  f-step
        predictors cannot be run with inputs.
    excitation : float, optional
        Standard deviation of the open-loop input or of the closed-loop
        excitation (default 1.0).
    feedback : array_like, (q, n), optional
        The stabilising feedback gain ``L`` of ``inputs="closed_loop"``.

    Returns
    -------
    MonteCarloResult
        Regret and square loss of each predictor for every run and step, and
        the per-step regret of the f-step predictors.

    Raises
    ------
    ValueError
        For invalid arguments (the message names the argument), including
        unknown or invalid predictor settings, an input predictor without
        inputs, an f-step predictor with them, and a feedback that does not
        stabilise the loop.
    """
    n_steps = _as_int(n_steps, "n_steps", 1)
    runs = _as_int(runs, "runs", 1)
    seed = _as_int(seed, "seed", 0, _MAX_UINT64)
    threads = 0 if threads is None else _as_int(threads, "threads", 1, 2**32 - 1)
    names, settings = _check_predictors(predictors)

    from . import _core

    if not isinstance(system, _core.LinearSystem):
        raise ValueError(f"system must be an onlinekf.LinearSystem, got {type(system).__name__}")
    mode, sigma, feedback = _check_inputs(system, inputs, excitation, feedback)
    # Validate each predictor's settings up front so errors name the predictor.
    kinds: dict[str, str] = {}
    horizons: dict[str, int] = {}
    for name, setting in zip(names, settings):
        kinds[name], horizons[name] = _validate_predictor(name, setting, system, mode)
    # The compiled runner gets the resolved kind; the result keeps the
    # settings as given.
    core_settings = [{**s, "kind": kinds[n]} for n, s in zip(names, settings)]

    report: Callable[[int, int], Any] | None = None
    if progress:
        report = progress if callable(progress) else _print_progress

    if report is None:
        chunks = [(0, runs)]
    else:
        # About 20 chunks, but never fewer runs per chunk than worker threads.
        workers = threads or os.cpu_count() or 1
        size = max(1, -(-runs // _PROGRESS_CHUNKS), min(workers, runs))
        chunks = [(first, min(size, runs - first)) for first in range(0, runs, size)]

    regret_parts: list[list[np.ndarray]] = [[] for _ in names]
    loss_parts: list[list[np.ndarray]] = [[] for _ in names]
    step_parts: list[list[np.ndarray]] = [[] for _ in names]
    t_inits: list[int | None] = [None] * len(names)
    done = 0
    if report is not None:
        report(0, runs)
    try:
        for first, count in chunks:
            series = _core._monte_carlo(
                system, n_steps, count, core_settings, seed, threads, first,
                mode, sigma, feedback,
            )
            if len(series) != len(names):
                raise RuntimeError(
                    f"_core._monte_carlo returned {len(series)} series for "
                    f"{len(names)} predictors"
                )
            for j, (start, regret, loss, by_step) in enumerate(series):
                if t_inits[j] is None:
                    t_inits[j] = int(start)
                elif t_inits[j] != int(start):
                    raise RuntimeError("t_init changed between chunks")
                regret_parts[j].append(np.asarray(regret, dtype=np.float64))
                loss_parts[j].append(np.asarray(loss, dtype=np.float64))
                if by_step is not None:
                    step_parts[j].append(np.asarray(by_step, dtype=np.float64))
            done += count
            if report is not None:
                report(done, runs)
    except BaseException:
        if report is _print_progress and done < runs:
            sys.stderr.write("\n")  # end the unfinished progress line
            sys.stderr.flush()
        raise

    def _join(parts: list[np.ndarray], axis: int = 0) -> np.ndarray:
        return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=axis)

    return MonteCarloResult(
        names=names,
        regret={n: _join(p) for n, p in zip(names, regret_parts)},
        square_loss={n: _join(p) for n, p in zip(names, loss_parts)},
        t_init={n: int(t) for n, t in zip(names, t_inits) if t is not None},
        n_steps=n_steps,
        runs=runs,
        seed=seed,
        settings=dict(zip(names, settings)),
        regret_by_step={n: _join(p, axis=1) for n, p in zip(names, step_parts) if p},
        kind=kinds,
        horizon=horizons,
        inputs=mode,
        excitation=None if mode == "none" else sigma,
    )
