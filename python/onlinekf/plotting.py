"""Plots of Monte Carlo regret experiments in the style of the paper's figures, on a log time axis
``t = k + 1``: :func:`plot_regret` (Fig. 1), :func:`plot_normalized_regret` (Fig. 2) and
:func:`plot_step_regret` (Section VI's f-step predictors).  matplotlib is imported only when a
plot is made; headless Linux (no DISPLAY, WAYLAND_DISPLAY or MPLBACKEND) gets the Agg backend.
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
    """Import and return ``matplotlib.pyplot``, choosing Agg when headless; ImportError without matplotlib."""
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
        result.times(name)  # its ValueError for a name that is not one of result's predictors
    return selected


def _draw(ax: Axes | None, ylabel: str, lines: Iterable[tuple[np.ndarray, np.ndarray, dict[str, Any], Any]],
          **legend: Any) -> Axes:
    """Draw ``lines`` (t, y, plot keywords, None or the half-width of a band to shade) on ``ax``
    (a new figure when None) with a log time axis, ``ylabel``, a grid and a legend."""
    if ax is None:
        _, ax = _pyplot().subplots(figsize=(6.4, 4.4), layout="constrained")
    for t, y, style, band in lines:
        (line,) = ax.plot(t, y, linewidth=1.5, **style)
        if band is not None:
            ax.fill_between(t, y - band, y + band, color=line.get_color(), alpha=0.25, linewidth=0)
    ax.set(xscale="log", xlabel="time t", ylabel=ylabel)
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(**legend)
    return ax


def plot_regret(result: MonteCarloResult, ax: Axes | None = None, names: str | Sequence[str] | None = None) -> Axes:
    """Plot the mean regret of ``names`` (default: all) with one sample standard deviation
    shaded (Fig. 1) on ``ax`` (default: a new figure); returns the axes."""
    selected = _names(result, names, result.names, "names must not be empty")
    lines = ((result.times(n) + 1.0, result.mean(n), {"label": n}, result.std(n)) for n in selected)
    return _draw(ax, "regret R_t", lines)


def plot_normalized_regret(result: MonteCarloResult, name: str | None = None, powers: Iterable[float] = (1, 2, 3, 4),
                           ax: Axes | None = None) -> Axes:
    """Plot the mean regret of ``name`` (default ``"β=2"`` if there is one, else the first)
    divided by ``(ln t)^k`` for each of ``powers`` (Fig. 2; NaN where ``ln t <= 0``); returns the axes."""
    if name is None:
        name = "\u03b2=2" if "\u03b2=2" in result.names else result.names[0]
    (name,) = _names(result, [name], (), "")
    exponents = [] if isinstance(powers, (str, bytes)) or not isinstance(powers, Iterable) else list(powers)
    if not exponents or not all(isinstance(k, numbers.Real) and not isinstance(k, bool) and math.isfinite(k)
                                for k in exponents):
        raise ValueError(f"powers must be a non-empty sequence of finite numbers, got {powers!r}")
    t = result.times(name) + 1.0
    log_t = np.log(t)
    mean, safe = np.where(log_t > 0, result.mean(name), np.nan), np.where(log_t > 0, log_t, 1.0)
    lines = ((t, mean / safe ** float(k), {"label": f"R_t / log^{float(k):g} t"}, None) for k in exponents)
    return _draw(ax, "normalized regret R_t / log^k t", lines, title=name)


_LINESTYLES = ("-", "--", ":", "-.")


def plot_step_regret(result: MonteCarloResult, ax: Axes | None = None,
                     names: str | Sequence[str] | None = None) -> Axes:
    """Plot the mean regret of each step ``j`` of the f-step predictors ``names`` (default: all
    of them; Section VI), the colour telling the step, the line style the predictor; returns the axes."""
    selected = _names(result, names, [n for n in result.names if n in result.regret_by_step],
                      "no f-step predictor to draw (names is empty or result has none)")
    for name in selected:
        if name not in result.regret_by_step:
            raise ValueError(f"{name!r} is not an f-step predictor (kind {result.kind[name]!r})")
    colors = _pyplot().rcParams["axes.prop_cycle"].by_key().get("color", [None])
    lines = ((result.times(name) + 1.0, result.mean(name, step=j),
              {"linestyle": _LINESTYLES[i % len(_LINESTYLES)], "color": colors[j % len(colors)], "label": f"{name}, j={j}"},
              None) for i, name in enumerate(selected) for j in range(result.horizon[name] + 1))
    return _draw(ax, "regret of step j", lines, fontsize="small", ncol=max(1, len(selected)))
