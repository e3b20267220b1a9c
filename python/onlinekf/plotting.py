"""Plots of Monte Carlo regret experiments in the style of the paper's figures.

:func:`plot_regret` draws Fig. 1 (mean regret with a one standard deviation band),
:func:`plot_normalized_regret` Fig. 2 (mean regret divided by powers of ``log t``) and
:func:`plot_step_regret` the regret of each step j of the f-step-ahead predictors of
Section VI, all on a logarithmic time axis.

matplotlib is imported only when a plot is made, so ``import onlinekf`` does not need it.
On Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY`` (and without ``MPLBACKEND``), the
non-interactive Agg backend is selected if matplotlib has not been imported yet.

Time axis: column ``c`` of a predictor's arrays is the regret after the observations
``y_0 ... y_k`` with ``k = t_init + c``, the paper's ``R_t`` at the 1-based time
``t = k + 1``; the plots use that ``t``.
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from ._experiments import MonteCarloResult

__all__ = ["plot_normalized_regret", "plot_regret", "plot_step_regret"]


def _pyplot() -> Any:
    """Import and return ``matplotlib.pyplot``, choosing Agg when headless.

    Raises ImportError if matplotlib is not installed.
    """
    headless = sys.platform.startswith("linux") and not any(
        os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "MPLBACKEND"))
    try:
        if headless and "matplotlib" not in sys.modules:
            import matplotlib as mpl

            mpl.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise ImportError("onlinekf.plotting needs matplotlib (pip install matplotlib)") from error
    return plt


def _names(result: MonteCarloResult, names: Any, default: Sequence[str], empty: str) -> list[str]:
    """The predictors to draw: ``names`` (a str or a sequence) or ``default``; ValueError
    with ``empty`` when there are none, or for a name that is not a predictor of ``result``."""
    selected = list(default) if names is None else [names] if isinstance(names, str) else list(names)
    if not selected:
        raise ValueError(empty)
    for name in selected:
        if not isinstance(name, str) or name not in result.names:
            raise ValueError(f"unknown predictor name {name!r}; known names: " + ", ".join(map(repr, result.names)))
    return selected


def _draw(ax: Axes | None, ylabel: str, lines: Iterable[tuple[np.ndarray, np.ndarray, dict[str, Any]]],
          band: Any = None, **legend: Any) -> Axes:
    """Draw ``lines`` (t, y, plot keywords) on ``ax`` (a new figure when None) with a log time
    axis, ``ylabel``, a grid and a legend; ``band(t, line)`` may shade around each line."""
    if ax is None:
        _, ax = _pyplot().subplots(figsize=(6.4, 4.4), layout="constrained")
    for t, y, style in lines:
        (line,) = ax.plot(t, y, linewidth=1.5, **style)
        if band is not None:
            band(t, line)
    ax.set_xscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(**legend)
    return ax


def _time(result: MonteCarloResult, name: str) -> np.ndarray:
    """The 1-based time ``t = k + 1`` of each column, as floats."""
    return result.times(name).astype(np.float64) + 1.0


def plot_regret(result: MonteCarloResult, ax: Axes | None = None, names: str | Sequence[str] | None = None) -> Axes:
    """Plot the mean regret with one (sample) standard deviation shaded (Fig. 1).

    Parameters
    ----------
    result : MonteCarloResult
        The experiment, from :func:`onlinekf.monte_carlo`.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.
    names : str or sequence of str, optional
        Predictors to draw, in this order (default: all of them).

    Returns the axes: logarithmic time axis ``time t``, mean ``regret R_t`` per predictor
    with its band, a legend and a grid.  ValueError if a name is unknown or ``names`` empty.
    """
    selected = _names(result, names, result.names, "names must not be empty")
    spread = {}

    def band(t: np.ndarray, line: Any) -> None:
        mean, std = spread[line.get_label()]
        line.axes.fill_between(t, mean - std, mean + std, color=line.get_color(), alpha=0.25, linewidth=0)

    for name in selected:
        spread[name] = (result.mean(name), result.std(name))
    return _draw(ax, "regret R_t", ((_time(result, n), spread[n][0], {"label": n}) for n in selected), band)


def plot_normalized_regret(result: MonteCarloResult, name: str | None = None, powers: Iterable[float] = (1, 2, 3, 4),
                           ax: Axes | None = None) -> Axes:
    """Plot one predictor's mean regret divided by ``(ln t)^k`` (Fig. 2).

    Parameters
    ----------
    result : MonteCarloResult
        The experiment, from :func:`onlinekf.monte_carlo`.
    name : str, optional
        The predictor; default ``"β=2"`` if there is one, else the first.
    powers : iterable of float, optional
        The exponents ``k`` (default 1, 2, 3, 4); one line per exponent.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.

    Returns the axes: logarithmic time axis, lines ``R_t / log^k t`` (natural logarithm;
    NaN where ``ln t <= 0``), the predictor's name as the legend title, a grid.  ValueError
    for an unknown name or invalid powers.
    """
    if name is None:
        name = "\u03b2=2" if "\u03b2=2" in result.names else result.names[0]
    (name,) = _names(result, [name], (), "")
    if isinstance(powers, (str, bytes)) or not isinstance(powers, Iterable):
        raise ValueError(f"powers must be a sequence of numbers, got {powers!r}")  # noqa: TRY004
    exponents = list(powers)
    if not exponents:
        raise ValueError("powers must not be empty")
    for k in exponents:
        if isinstance(k, bool) or not isinstance(k, numbers.Real) or not math.isfinite(float(k)):
            raise ValueError(f"powers must be finite numbers, got {k!r}")
    t = _time(result, name)
    log_t = np.log(t)
    mean = np.where(log_t > 0, result.mean(name), np.nan)
    safe = np.where(log_t > 0, log_t, 1.0)
    lines = ((t, mean / safe ** float(k), {"label": f"R_t / log^{float(k):g} t"}) for k in exponents)
    return _draw(ax, "normalized regret R_t / log^k t", lines, title=name)


_LINESTYLES = ("-", "--", ":", "-.")


def plot_step_regret(result: MonteCarloResult, ax: Axes | None = None,
                     names: str | Sequence[str] | None = None) -> Axes:
    """Plot the mean regret of each step ``j`` of f-step predictors (Section VI).

    Parameters
    ----------
    result : MonteCarloResult
        An experiment with f-step predictors (``kind == "multi_step"``).
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.
    names : str or sequence of str, optional
        Predictors to draw (default: every f-step predictor of ``result``).

    Returns the axes: logarithmic time axis ``time t`` (column ``c`` sums the step-``j``
    terms of the targets ``y_{t_init + j} ... y_k``, ``t = k + 1``), a line per predictor and
    step labelled ``"name, j=…"``, the colour telling the step, the line style the predictor.
    ValueError if a name is unknown or not an f-step predictor, or nothing is left to draw.
    """
    selected = _names(result, names, [n for n in result.names if n in result.regret_by_step],
                      "no f-step predictor to draw (names is empty or result has none)")
    for name in selected:
        if name not in result.regret_by_step:
            raise ValueError(f"{name!r} is not an f-step predictor (kind {result.kind[name]!r})")
    colors = _pyplot().rcParams["axes.prop_cycle"].by_key().get("color", [None])
    lines = ((_time(result, name), result.mean(name, step=j),
              {"linestyle": _LINESTYLES[i % len(_LINESTYLES)], "color": colors[j % len(colors)], "label": f"{name}, j={j}"})
             for i, name in enumerate(selected) for j in range(result.horizon[name] + 1))
    return _draw(ax, "regret of step j", lines, fontsize="small", ncol=max(1, len(selected)))
