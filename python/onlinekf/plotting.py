"""Plots of Monte Carlo regret experiments in the style of the paper's figures.

:func:`plot_regret` draws Fig. 1 (mean regret with a one standard deviation
band on a logarithmic time axis), :func:`plot_normalized_regret` draws
Fig. 2 (mean regret divided by powers of ``log t``) and
:func:`plot_step_regret` the regret of each step j of the f-step-ahead
predictors of Section VI.

matplotlib is imported only when a plot is made, so ``import onlinekf`` does
not need it.  On Linux without ``DISPLAY`` or ``WAYLAND_DISPLAY`` (and without
``MPLBACKEND``), the non-interactive Agg backend is selected if matplotlib has
not been imported yet.

Time axis: column ``c`` of a predictor's arrays is the regret after the
observations ``y_0 ... y_k`` with ``k = t_init + c``, which is the paper's
``R_t`` at the 1-based time ``t = k + 1``; the plots use that ``t``.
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

    Returns
    -------
    module
        ``matplotlib.pyplot``.

    Raises
    ------
    ImportError
        If matplotlib is not installed.
    """
    headless = (
        sys.platform.startswith("linux")
        and not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
        and not os.environ.get("MPLBACKEND")
    )
    try:
        if headless and "matplotlib" not in sys.modules:
            import matplotlib as mpl

            mpl.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as error:
        raise ImportError(
            "onlinekf.plotting needs matplotlib (pip install matplotlib)"
        ) from error
    return plt


def _axes(ax: Axes | None) -> Axes:
    """Return ``ax``, or the axes of a new figure when it is ``None``."""
    if ax is not None:
        return ax
    plt = _pyplot()
    _, new_ax = plt.subplots(figsize=(6.4, 4.4), layout="constrained")
    return new_ax


def _check_name(result: MonteCarloResult, name: Any) -> str:
    """Raise ``ValueError`` unless ``name`` is a predictor of ``result``."""
    if not isinstance(name, str) or name not in result.names:
        raise ValueError(
            f"unknown predictor name {name!r}; known names: "
            + ", ".join(repr(n) for n in result.names)
        )
    return name


def _time(result: MonteCarloResult, name: str) -> np.ndarray:
    """Return the 1-based time ``t = k + 1`` of each column as floats."""
    return result.times(name).astype(np.float64) + 1.0


def plot_regret(
    result: MonteCarloResult,
    ax: Axes | None = None,
    names: str | Sequence[str] | None = None,
) -> Axes:
    """Plot the mean regret with one standard deviation shaded (Fig. 1).

    Parameters
    ----------
    result : MonteCarloResult
        The experiment, from :func:`onlinekf.monte_carlo`.
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.
    names : str or sequence of str, optional
        Predictors to draw, in this order (default: all of them).

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on: logarithmic time axis ``time t``, mean regret
        ``regret R_t`` over the runs per predictor with a shaded band of one
        (sample) standard deviation, a legend and a grid.

    Raises
    ------
    ValueError
        If a name is not a predictor of ``result`` or ``names`` is empty.
    """
    if names is None:
        selected = list(result.names)
    elif isinstance(names, str):
        selected = [names]
    else:
        selected = list(names)
    if not selected:
        raise ValueError("names must not be empty")
    for name in selected:
        _check_name(result, name)

    ax = _axes(ax)
    for name in selected:
        t = _time(result, name)
        mean = result.mean(name)
        std = result.std(name)
        (line,) = ax.plot(t, mean, label=name, linewidth=1.5)
        ax.fill_between(
            t, mean - std, mean + std, color=line.get_color(), alpha=0.25, linewidth=0
        )
    ax.set_xscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel("regret R_t")
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend()
    return ax


def _check_powers(powers: Iterable[float]) -> list[float]:
    """Validate the powers of ``log t``: a non-empty list of finite numbers."""
    if isinstance(powers, (str, bytes)) or not isinstance(powers, Iterable):
        raise ValueError(f"powers must be a sequence of numbers, got {powers!r}")  # noqa: TRY004
    values = list(powers)
    if not values:
        raise ValueError("powers must not be empty")
    for k in values:
        if (
            isinstance(k, bool)
            or not isinstance(k, numbers.Real)
            or not math.isfinite(float(k))
        ):
            raise ValueError(f"powers must be finite numbers, got {k!r}")
    return values


def plot_normalized_regret(
    result: MonteCarloResult,
    name: str | None = None,
    powers: Iterable[float] = (1, 2, 3, 4),
    ax: Axes | None = None,
) -> Axes:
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

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on: logarithmic time axis, lines labelled
        ``R_t / log^k t`` (natural logarithm; NaN where ``ln t <= 0``), the
        predictor's name as the legend title, and a grid.

    Raises
    ------
    ValueError
        For an unknown name or invalid powers.
    """
    if name is None:
        name = "\u03b2=2" if "\u03b2=2" in result.names else result.names[0]
    _check_name(result, name)
    exponents = _check_powers(powers)

    ax = _axes(ax)
    t = _time(result, name)
    mean = result.mean(name)
    log_t = np.log(t)
    positive = log_t > 0
    for k in exponents:
        normalized = np.full(mean.shape, np.nan)
        normalized[positive] = mean[positive] / log_t[positive] ** float(k)
        ax.plot(t, normalized, label=f"R_t / log^{float(k):g} t", linewidth=1.5)
    ax.set_xscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel("normalized regret R_t / log^k t")
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(title=name)
    return ax


_LINESTYLES = ("-", "--", ":", "-.")


def plot_step_regret(
    result: MonteCarloResult,
    ax: Axes | None = None,
    names: str | Sequence[str] | None = None,
) -> Axes:
    """Plot the mean regret of each step ``j`` of f-step predictors (Section VI).

    Parameters
    ----------
    result : MonteCarloResult
        An experiment with f-step predictors (``kind == "multi_step"``).
    ax : matplotlib.axes.Axes, optional
        Where to draw; a new figure is made when omitted.
    names : str or sequence of str, optional
        Predictors to draw (default: every f-step predictor of ``result``).

    Returns
    -------
    matplotlib.axes.Axes
        The axes drawn on: logarithmic time axis ``time t`` (the target
        time: column ``c`` sums the step-``j`` terms of ``y_{t_init + j}
        ... y_k``, ``t = k + 1``), one line per predictor and step labelled
        ``"name, j=…"``, the colour telling the step and the line style the
        predictor; a legend and a grid.

    Raises
    ------
    ValueError
        If a name is unknown or not an f-step predictor, or nothing is left
        to draw.
    """
    if names is None:
        selected = [n for n in result.names if n in result.regret_by_step]
    elif isinstance(names, str):
        selected = [names]
    else:
        selected = list(names)
    if not selected:
        raise ValueError("no f-step predictor to draw (names is empty or result has none)")
    for name in selected:
        _check_name(result, name)
        if name not in result.regret_by_step:
            raise ValueError(f"{name!r} is not an f-step predictor (kind {result.kind[name]!r})")

    ax = _axes(ax)
    colors = _pyplot().rcParams["axes.prop_cycle"].by_key().get("color", [None])
    t_all = {name: _time(result, name) for name in selected}
    for i, name in enumerate(selected):
        style = _LINESTYLES[i % len(_LINESTYLES)]
        for j in range(result.horizon[name] + 1):
            ax.plot(
                t_all[name],
                result.mean(name, step=j),
                linestyle=style,
                color=colors[j % len(colors)],
                label=f"{name}, j={j}",
                linewidth=1.5,
            )
    ax.set_xscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel("regret of step j")
    ax.grid(True, which="major", alpha=0.5)
    ax.grid(True, which="minor", alpha=0.15)
    ax.legend(fontsize="small", ncol=max(1, len(selected)))
    return ax
