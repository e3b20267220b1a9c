"""Command line interface: ``onlinekf`` (also ``python -m onlinekf``).

Subcommands:

``figure1``
    The paper's Fig. 1: Monte Carlo regret of the online predictor with past
    horizons ``β ln t`` (β = 1, 2, 3) and the constant ``p = 4`` on the
    Section V system; writes the figure and prints the regret table.
``figure2``
    The paper's Fig. 2: the β = 2 regret normalized by ``log^k t``.
``figure-fstep``
    Section VI's f-step-ahead predictor: regret per step j and summed, for
    past horizons ``β ln t`` and a short constant one.
``figure-inputs``
    Section VI's predictor with inputs vs the output-only predictor, with
    open-loop and with closed-loop inputs.
``predict``
    Runs the online predictor over a CSV file of observations and writes the
    one-step-ahead predictions as CSV.

Exit codes: 0 success, 1 missing matplotlib or a figure that cannot be
written, 2 invalid arguments or input (a one-line message on stderr), 130
interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import IO, Any

import numpy as np

__all__ = ["build_parser", "main"]

_PROG = "onlinekf"
_AUTO_PROGRESS_WORK = 200_000  # runs * n_steps from which progress is shown
_BETA = "\u03b2"
_PM = "\u00b1"


class InputError(Exception):
    """A malformed observations file; the message names the file and row."""


# --------------------------------------------------------------------------
# argument types


def _int_at_least(minimum: int) -> Callable[[str], int]:
    """Return an argparse type that parses an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer, got {text!r}"
            ) from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


def _float_at_least(minimum: float, strict: bool = False) -> Callable[[str], float]:
    """Return an argparse type that parses a finite float >= (or >) ``minimum``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            relation = ">" if strict else ">="
            raise argparse.ArgumentTypeError(f"must be finite and {relation} {minimum:g}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def _delimiter(text: str) -> str:
    r"""Parse ``--delimiter``: one character; ``\t`` or ``tab`` mean a tab."""
    if text in ("\\t", "tab", "TAB"):
        return "\t"
    if len(text) != 1:
        raise argparse.ArgumentTypeError(
            f"must be a single character (or \\t), got {text!r}"
        )
    if text in '\r\n"' or text.isalnum() or text in ".+-_":
        raise argparse.ArgumentTypeError(f"{text!r} cannot separate numbers")
    return text


def _version() -> str:
    """Return the installed version of the package, or ``unknown``."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        try:
            return version("onlinekf")
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - Python < 3.8
        pass
    package = sys.modules.get(__package__ or "onlinekf")
    return str(getattr(package, "__version__", "unknown"))


_PREDICT_HELP = """\
Run the online predictor (Algorithm 1) over a CSV file of observations and
write the one-step-ahead predictions to stdout as CSV.

Input: one row per time step k, one numeric column per output (m columns).
An optional single header line is allowed when none of its fields is a
number; it is then echoed as the first output line.  Blank lines at the end
are ignored.  Ragged rows, empty or non-numeric cells, NaN or Inf give a
one-line error naming the file and the row, and exit code 2.  '-' reads
stdin.

Output: one row per input row and one column per output, separated by the
input delimiter.  Row k is the prediction of y_k from rows 0 .. k-1, written
with full precision (shortest repr that round-trips).  The first t_init rows
(the warm-up, where there is no prediction yet) have empty fields, e.g. ",,"
for three outputs (an empty line for one output).
"""


def build_parser() -> argparse.ArgumentParser:
    """Build the ``onlinekf`` argument parser.

    Returns
    -------
    argparse.ArgumentParser
        The parser, with subcommands ``figure1``, ``figure2``,
        ``figure-fstep``, ``figure-inputs`` and ``predict``; each sets
        ``func`` to its handler.
    """
    parser = argparse.ArgumentParser(
        prog=_PROG,
        description=(
            "Online learning of the Kalman filter with logarithmic regret "
            "(Tsiamis & Pappas): reproduce the paper's figures or predict "
            "a CSV of observations."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    commands = parser.add_subparsers(
        dest="command", metavar="command", title="commands", required=True
    )

    def experiment_parser(
        name: str, summary: str, out: str, description: str | None = None
    ) -> argparse.ArgumentParser:
        sub = commands.add_parser(
            name,
            help=summary,
            description=description or summary,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        sub.add_argument(
            "--runs",
            type=_int_at_least(1),
            default=1000,
            help="Monte Carlo runs (default: 1000)",
        )
        sub.add_argument(
            "--n-steps",
            type=_int_at_least(1),
            default=1000,
            help="time steps N per run (default: 1000)",
        )
        sub.add_argument(
            "--seed",
            type=_int_at_least(0),
            default=0,
            help="base seed (default: 0)",
        )
        sub.add_argument(
            "--threads",
            type=_int_at_least(1),
            default=None,
            help="worker threads (default: all cores)",
        )
        sub.add_argument(
            "--out",
            default=out,
            help=f"figure file; the format follows the extension (default: {out})",
        )
        sub.add_argument(
            "--progress",
            action=argparse.BooleanOptionalAction,
            default=None,
            help="show progress on stderr (default: when runs * n_steps >= "
            f"{_AUTO_PROGRESS_WORK})",
        )
        return sub

    fig1 = experiment_parser(
        "figure1",
        "Fig. 1: regret of past horizons beta ln t (beta = 1, 2, 3) and p = 4 "
        "on the Section V system, mean +- std over runs",
        "fig1.png",
    )
    fig1.set_defaults(func=_cmd_figure1)
    fig2 = experiment_parser(
        "figure2",
        "Fig. 2: regret of beta = 2 normalized by log^k t, k = 1 .. 4",
        "fig2.png",
    )
    fig2.set_defaults(func=_cmd_figure2)

    fstep = experiment_parser(
        "figure-fstep",
        "Section VI: regret of the f-step-ahead predictor per step j and summed, "
        "past horizons beta ln t vs a short constant one",
        "fig_fstep.png",
        _FSTEP_HELP,
    )
    fstep.add_argument(
        "--horizon",
        type=_int_at_least(0),
        default=2,
        help="future horizon f: predictions of y_k ... y_{k+f} (default: 2)",
    )
    fstep.add_argument(
        "--beta",
        type=_float_at_least(0.0, strict=True),
        default=2.0,
        help="past horizon p = ceil(beta ln T) of the learning predictor (default: 2)",
    )
    fstep.add_argument(
        "--past-horizon",
        type=_int_at_least(1),
        default=4,
        help="the constant past horizon of the baseline (default: 4, the paper's p = 4)",
    )
    fstep.add_argument(
        "--system",
        choices=tuple(_FSTEP_SYSTEMS),
        default="paper",
        help="paper: the Section V system; stable: a stable two-output system "
        "(see the description) (default: paper)",
    )
    fstep.set_defaults(func=_cmd_figure_fstep)

    inputs = experiment_parser(
        "figure-inputs",
        "Section VI: regret of the predictor with inputs vs the output-only "
        "predictor, with open-loop and closed-loop inputs",
        "fig_inputs.png",
        _INPUTS_HELP,
    )
    inputs.add_argument(
        "--beta",
        type=_float_at_least(0.0, strict=True),
        default=2.0,
        help="past horizon p = ceil(beta ln T) of both predictors (default: 2)",
    )
    inputs.add_argument(
        "--excitation",
        type=_float_at_least(0.0),
        default=1.0,
        help="standard deviation of the open-loop input and of the closed-loop "
        "excitation (default: 1)",
    )
    inputs.set_defaults(func=_cmd_figure_inputs)

    predict = commands.add_parser(
        "predict",
        help="one-step-ahead predictions for a CSV of observations",
        description=_PREDICT_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    predict.add_argument("observations", help="CSV file of observations, '-' for stdin")
    predict.add_argument(
        "--beta",
        type=float,
        default=2.0,
        help="past horizon p = ceil(beta ln T) per epoch (default: 2)",
    )
    predict.add_argument(
        "--lam",
        type=float,
        default=1.0,
        help="ridge regularization lambda (default: 1)",
    )
    predict.add_argument(
        "--t-init",
        type=_int_at_least(1),
        default=None,
        help="warm-up length T_init (default: ceil(2 beta ln 2 beta), raised "
        "until the first past horizon fits)",
    )
    predict.add_argument(
        "--past-horizon",
        type=_int_at_least(1),
        default=None,
        help="constant past horizon p instead of beta ln T",
    )
    predict.add_argument(
        "--method",
        choices=("auto", "square_root", "sherman_morrison"),
        default="auto",
        help="rank-one update inside an epoch (default: auto)",
    )
    predict.add_argument(
        "--delimiter",
        type=_delimiter,
        default=",",
        help="field separator of input and output, one character; \\t for a "
        "tab (default: ,)",
    )
    predict.set_defaults(func=_cmd_predict)
    return parser


# --------------------------------------------------------------------------
# figure1 / figure2


def _fig1_predictors() -> dict[str, dict[str, Any]]:
    """Return the predictors of the paper's Fig. 1 (T_init = 20, lambda = 1)."""
    predictors: dict[str, dict[str, Any]] = {
        f"{_BETA}={beta}": {"beta": float(beta), "lam": 1.0, "t_init": 20}
        for beta in (1, 2, 3)
    }
    predictors["p=4"] = {"past_horizon": 4, "lam": 1.0, "t_init": 20}
    return predictors


class _FigureError(Exception):
    """matplotlib is missing or the figure cannot be written (exit code 1)."""


def _check_figure_output(path: str) -> None:
    """Fail before a long experiment if the figure could not be saved."""
    from . import plotting

    try:
        plotting._pyplot()
    except ImportError as error:
        raise _FigureError(str(error)) from None
    from matplotlib.backend_bases import FigureCanvasBase

    extension = os.path.splitext(path)[1][1:].lower()
    supported = FigureCanvasBase.get_supported_filetypes()
    if extension and extension not in supported:
        raise ValueError(
            f"--out {path!r}: unsupported figure format {extension!r} "
            f"(supported: {', '.join(sorted(supported))})"
        )
    directory = os.path.dirname(path) or "."
    if not os.path.isdir(directory):
        raise _FigureError(f"cannot write {path!r}: no directory {directory!r}")


def _save(ax: Any, path: str) -> None:
    """Save the figure of ``ax`` at 150 dpi and close it."""
    import matplotlib.pyplot as plt

    figure = ax.figure
    try:
        figure.savefig(path, dpi=150)
    except OSError as error:
        raise _FigureError(f"cannot write {path!r}: {error}") from None
    finally:
        plt.close(figure)
    print(f"[onlinekf] wrote {path}", file=sys.stderr)


def _run_experiment(
    args: argparse.Namespace,
    predictors: dict[str, dict[str, Any]],
    system: Any = None,
    **inputs: Any,
) -> Any:
    """Run ``monte_carlo`` (on the paper's system by default) with the common flags."""
    from . import _core
    from ._experiments import monte_carlo

    progress = args.progress
    if progress is None:
        progress = args.runs * args.n_steps >= _AUTO_PROGRESS_WORK
    return monte_carlo(
        _core.paper_system() if system is None else system,
        args.n_steps,
        args.runs,
        predictors,
        seed=args.seed,
        threads=args.threads,
        progress=progress,
        **inputs,
    )


def _describe(args: argparse.Namespace) -> str:
    """Describe the experiment size for the table titles."""
    return (
        f"{args.runs} runs x {args.n_steps} steps, T_init = 20, lambda = 1, "
        f"seed {args.seed}"
    )


def _cmd_figure1(args: argparse.Namespace) -> int:
    """Run ``onlinekf figure1``."""
    from .plotting import plot_regret

    _check_figure_output(args.out)
    result = _run_experiment(args, _fig1_predictors())
    print(
        "Fig. 1 (Tsiamis & Pappas, Section V): regret R_t of Algorithm 1 vs the "
        f"Kalman filter, {_describe(args)}; mean {_PM} std over runs"
    )
    print(result.format_table())
    sys.stdout.flush()
    ax = plot_regret(result)
    ax.set_title(f"Section V system, {args.runs} runs")
    _save(ax, args.out)
    return 0


def _normalized_table(result: Any, name: str, powers: Sequence[int]) -> str:
    """Return an aligned table of mean R_t and R_t / log^k t at checkpoints."""
    from ._experiments import _align

    lines = [["t", "R_t", *(f"R_t/log^{k} t" for k in powers)]]
    for t, cells in result.table():
        if name not in cells:
            continue
        mean = cells[name][0]
        log_t = math.log(t)
        line = [str(t), f"{mean:.1f}"]
        line.extend(f"{mean / log_t**k:#.4g}" if log_t > 0 else "-" for k in powers)
        lines.append(line)
    return _align(lines)


def _cmd_figure2(args: argparse.Namespace) -> int:
    """Run ``onlinekf figure2``."""
    from .plotting import plot_normalized_regret

    _check_figure_output(args.out)
    name = f"{_BETA}=2"
    result = _run_experiment(args, {name: {"beta": 2.0, "lam": 1.0, "t_init": 20}})
    powers = (1, 2, 3, 4)
    print(
        f"Fig. 2 (Tsiamis & Pappas, Section V): mean regret R_t of {name} "
        f"normalized by log^k t (natural log), {_describe(args)}"
    )
    print(_normalized_table(result, name, powers))
    sys.stdout.flush()
    ax = plot_normalized_regret(result, name=name, powers=powers)
    ax.set_title(f"Section V system, {args.runs} runs")
    _save(ax, args.out)
    return 0


# --------------------------------------------------------------------------
# figure-fstep / figure-inputs (Section VI)

_STABLE_SYSTEM_TEXT = (
    "A = [[0.8, 0.3, 0], [-0.2, 0.7, 0.1], [0, 0.1, 0.5]], C = [[1, 0, 0], [0, 1, 1]], "
    "Q = 0.5 I, R = 0.3 I"
)

_FSTEP_HELP = f"""\
Section VI of Tsiamis & Pappas, "f-steps ahead predictor": at each time k the
predictor forecasts y_k ... y_(k+f) from y_0 ... y_(k-1) by regressing the
future outputs on the past p ones.  Its regret is eq. (4) with
Y_k = [y_k; ...; y_(k+f)] in place of y_k, against the Kalman forecast
C A^j x^_k; it is shown per step j and summed over j, for the past horizons
p = ceil(beta ln T) of Algorithm 1 and for a short constant past horizon.

Systems: paper = the Section V system (A = [[1, 1, 0], [0, 1, 1], [0, 0, 0.9]],
C = [1, 0, 0], Q = I, R = 1); stable = {_STABLE_SYSTEM_TEXT}.
T_init = 20, lambda = 1.  Prints the summed regret (mean +- std over runs) and
the mean regret of each step; writes the figure.
"""

_INPUTS_HELP = """\
Section VI of Tsiamis & Pappas, "Prediction with inputs", on the Section V
system driven through B = [0; 0; 1]:
  x_(k+1) = A x_k + B u_k + w_k,  y_k = C x_k + v_k.
The predictor with inputs regresses y_k on the past p outputs and inputs; the
output-only predictor (Algorithm 1) sees the outputs alone.  Both are scored
against the Kalman filter driven by the inputs, with
  open loop:   white inputs u_k ~ N(0, excitation^2), and
  closed loop: u_k = -L x^_k + excitation * xi_k, with L the LQR gain of
               Q_c = I, R_c = 1 (onlinekf.solve_dare), which stabilises the
               marginally stable plant.
T_init = 20, lambda = 1.  Prints one regret table per experiment (mean +- std
over runs); writes the figure (log-log axes, one panel per experiment).
"""


def _stable_two_output_system() -> Any:
    """The stable two-output system of ``figure-fstep --system stable``."""
    from . import _core

    A = [[0.8, 0.3, 0.0], [-0.2, 0.7, 0.1], [0.0, 0.1, 0.5]]
    C = [[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]
    return _core.LinearSystem(A, C, 0.5 * np.eye(3), 0.3 * np.eye(2))


def _paper_system() -> Any:
    """The Section V system."""
    from . import _core

    return _core.paper_system()


#: figure-fstep --system choices: name -> (factory, description).
_FSTEP_SYSTEMS: dict[str, tuple[Callable[[], Any], str]] = {
    "paper": (_paper_system, "Section V system"),
    "stable": (_stable_two_output_system, "stable two-output system"),
}


def _fstep_predictors(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The two f-step predictors of ``figure-fstep``."""
    common = {"horizon": args.horizon, "lam": 1.0, "t_init": 20}
    return {
        f"{_BETA}={args.beta:g}": {"beta": args.beta, **common},
        f"p={args.past_horizon}": {"past_horizon": args.past_horizon, **common},
    }


def _step_table(result: Any) -> str:
    """Aligned table of the mean regret of each step j of each predictor."""
    from ._experiments import _align

    columns = [(name, j) for name in result.names for j in range(result.horizon[name] + 1)]
    lines = [["t", *(f"{name} j={j}" for name, j in columns)]]
    tables = {j: dict(result.table(step=j)) for j in {j for _, j in columns}}
    for t, _ in result.table():
        line = [str(t)]
        for name, j in columns:
            cell = tables[j][t].get(name)
            line.append("-" if cell is None else f"{cell[0]:.1f}")
        lines.append(line)
    return _align(lines)


def _cmd_figure_fstep(args: argparse.Namespace) -> int:
    """Run ``onlinekf figure-fstep``."""
    from .plotting import _pyplot, plot_regret, plot_step_regret

    _check_figure_output(args.out)
    factory, label = _FSTEP_SYSTEMS[args.system]
    predictors = _fstep_predictors(args)
    result = _run_experiment(args, predictors, system=factory())
    print(
        "f-step-ahead prediction (Tsiamis & Pappas, Section VI): regret of "
        f"Y_k = [y_k ... y_k+{args.horizon}] vs the Kalman forecast C A^j x^_k, "
        f"{label}, {_describe(args)}"
    )
    print(f"Summed over j = 0 .. {args.horizon} (mean {_PM} std over runs):")
    print(result.format_table())
    print("Per step j (mean over runs):")
    print(_step_table(result))
    sys.stdout.flush()
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(11.0, 4.4), layout="constrained")
    plot_regret(result, ax=left)
    left.set_title(f"summed over j = 0 .. {args.horizon}")
    plot_step_regret(result, ax=right)
    right.set_yscale("log")  # the steps differ by orders of magnitude
    right.set_title("per step j")
    figure.suptitle(f"f-step-ahead prediction, {label}, {args.runs} runs")
    _save(left, args.out)
    return 0


def _inputs_experiments(args: argparse.Namespace, system: Any, L: np.ndarray) -> list[tuple[str, Any]]:
    """Run the open-loop and closed-loop experiments of ``figure-inputs``."""
    predictors = {
        f"inputs {_BETA}={args.beta:g}": {"kind": "input", "beta": args.beta, "lam": 1.0, "t_init": 20},
        f"outputs only {_BETA}={args.beta:g}": {"beta": args.beta, "lam": 1.0, "t_init": 20},
    }
    return [
        ("open loop", _run_experiment(args, predictors, system, inputs="open_loop", excitation=args.excitation)),
        (
            "closed loop",
            _run_experiment(args, predictors, system, inputs="closed_loop", excitation=args.excitation, feedback=L),
        ),
    ]


def _inputs_system() -> tuple[Any, np.ndarray]:
    """The Section V system with B = [0; 0; 1] and its LQR gain (Q_c = I, R_c = 1)."""
    from . import _core

    A = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 0.9]])
    B = np.array([[0.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    system = _core.LinearSystem(A, C, np.eye(3), np.eye(1), B=B)
    X = _core.solve_dare(A, B, np.eye(3), np.eye(1))
    L = np.linalg.solve(np.eye(1) + B.T @ X @ B, B.T @ X @ A)
    return system, L


def _cmd_figure_inputs(args: argparse.Namespace) -> int:
    """Run ``onlinekf figure-inputs``."""
    from .plotting import _pyplot, plot_regret

    _check_figure_output(args.out)
    system, L = _inputs_system()
    rho = float(max(abs(np.linalg.eigvals(system.A - system.B @ L))))
    print(
        "Prediction with inputs (Tsiamis & Pappas, Section VI): Section V system, "
        f"B = [0; 0; 1], excitation {args.excitation:g}, {_describe(args)}"
    )
    print(
        f"Closed loop: u_k = -L x^_k + excitation xi_k, L = "
        f"[{', '.join(f'{v:.4f}' for v in L[0])}] (LQR, Q_c = I, R_c = 1), "
        f"rho(A - B L) = {rho:.4f}"
    )
    experiments = _inputs_experiments(args, system, L)
    for label, result in experiments:
        print(f"{label.capitalize()}, regret R_t (mean {_PM} std over runs):")
        print(result.format_table())
    sys.stdout.flush()
    plt = _pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(11.0, 4.4), layout="constrained")
    for ax, (label, result) in zip(axes, experiments):
        plot_regret(result, ax=ax)
        ax.set_yscale("log")
        ax.set_title(label)
    figure.suptitle(f"Prediction with inputs, Section V system with B = [0; 0; 1], {args.runs} runs")
    _save(axes[0], args.out)
    return 0


# --------------------------------------------------------------------------
# predict


def _is_number(text: str) -> bool:
    """Return whether ``float`` accepts ``text`` (NaN and Inf included)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def _records(
    stream: IO[str], label: str, delimiter: str
) -> Iterator[tuple[int, list[str]]]:
    """Yield ``(row number, fields)`` of a CSV stream, rows numbered from 1."""
    reader = csv.reader(stream, delimiter=delimiter)
    row = 0
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            return
        except csv.Error as error:
            raise InputError(f"{label}: row {row + 1}: {error}") from None
        row += 1
        yield row, fields


def read_observations(
    stream: IO[str], label: str, delimiter: str = ","
) -> tuple[list[str] | None, np.ndarray]:
    """Parse a numeric CSV of observations.

    Parameters
    ----------
    stream : text file
        The CSV text.
    label : str
        The file name used in error messages.
    delimiter : str, optional
        The field separator (default ``,``).

    Returns
    -------
    header : list of str or None
        The header fields, when the first line is a header (none of its
        fields is a number).
    observations : ndarray
        Shape ``(N, m)``, float64, all finite.

    Raises
    ------
    InputError
        For an empty file, a blank line before the end, ragged rows, empty or
        non-numeric cells, or NaN/Inf; the message names the file and row.
    """
    header: list[str] | None = None
    width = 0
    values: list[float] = []
    n_rows = 0
    blank_row = 0  # first blank row not yet followed by data (0: none)
    for row, fields in _records(stream, label, delimiter):
        cells = [cell.strip() for cell in fields]
        if row == 1 and cells:
            cells[0] = cells[0].lstrip("\ufeff").strip()  # a byte order mark
        if len(cells) <= 1 and not any(cells):
            blank_row = blank_row or row
            continue
        if blank_row:
            raise InputError(f"{label}: row {blank_row}: blank line inside the data")
        if row == 1 and not any(_is_number(cell) for cell in cells):
            header = cells
            width = len(cells)
            continue
        if width == 0:
            width = len(cells)
        elif len(cells) != width:
            raise InputError(
                f"{label}: row {row}: {len(cells)} fields, expected {width} "
                "(ragged rows)"
            )
        for column, cell in enumerate(cells, start=1):
            if not cell:
                raise InputError(f"{label}: row {row}, column {column}: empty cell")
            try:
                value = float(cell)
            except ValueError:
                raise InputError(
                    f"{label}: row {row}, column {column}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise InputError(
                    f"{label}: row {row}, column {column}: {cell!r} is not finite "
                    "(NaN and Inf are not allowed)"
                )
            values.append(value)
        n_rows += 1
    if n_rows == 0:
        what = "only a header" if header is not None else "no data (empty file)"
        raise InputError(f"{label}: {what}: expected at least one row of numbers")
    return header, np.asarray(values, dtype=np.float64).reshape(n_rows, width)


def _open_input(path: str) -> tuple[IO[str], str, bool]:
    """Open ``path`` (``-`` for stdin); return the stream, label, and ownership."""
    if path == "-":
        return sys.stdin, "<stdin>", False
    try:
        stream = open(path, encoding="utf-8-sig", newline="")  # noqa: SIM115
    except OSError as error:
        reason = error.strerror or str(error)
        raise InputError(f"{path}: cannot open: {reason}") from None
    return stream, path, True


def _cmd_predict(args: argparse.Namespace) -> int:
    """Run ``onlinekf predict``."""
    stream, label, owned = _open_input(args.observations)
    try:
        header, observations = read_observations(stream, label, args.delimiter)
    except UnicodeDecodeError as error:
        raise InputError(f"{label}: not UTF-8 text ({error.reason})") from None
    finally:
        if owned:
            stream.close()

    from . import _core

    n_rows, m = observations.shape
    predictor = _core.OnlinePredictor(
        m,
        beta=args.beta,
        lam=args.lam,
        t_init=args.t_init,
        past_horizon=args.past_horizon,
        method=args.method,
    )
    predictions = np.asarray(predictor.predict_sequence(observations), dtype=np.float64)
    if predictions.shape != (n_rows, m):
        raise RuntimeError(
            f"predict_sequence returned shape {predictions.shape}, expected "
            f"{(n_rows, m)}"
        )
    t_init = int(predictor.t_init)

    out = sys.stdout
    delimiter = args.delimiter
    if header is not None:
        csv.writer(out, delimiter=delimiter, lineterminator="\n").writerow(header)
    warm_up = delimiter * (m - 1) + "\n"
    lines: list[str] = []
    for k, row in enumerate(predictions.tolist()):
        if k < t_init:
            lines.append(warm_up)
        else:
            lines.append(delimiter.join(map(repr, row)) + "\n")
        if len(lines) >= 4096:
            out.write("".join(lines))
            lines.clear()
    out.write("".join(lines))
    out.flush()
    return 0


# --------------------------------------------------------------------------
# entry point


def _tolerate_unencodable_output() -> None:
    """Let stdout/stderr replace characters (β, ±) their encoding lacks."""
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        encoding = getattr(stream, "encoding", None) or "ascii"
        if reconfigure is None or getattr(stream, "errors", "strict") != "strict":
            continue
        try:
            (_BETA + _PM).encode(encoding)
        except (UnicodeEncodeError, LookupError):
            with contextlib.suppress(ValueError, OSError):
                reconfigure(errors="replace")


def _exit_code(code: object) -> int:
    """Map a ``SystemExit.code`` to an int exit status."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``onlinekf`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0 on success, 1 when matplotlib is missing or the
        figure cannot be written, 2 for invalid arguments or input (the
        message goes to stderr), 130 when interrupted.
    """
    _tolerate_unencodable_output()
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exit_:
        return _exit_code(exit_.code)
    where = f"{_PROG} {args.command}"
    try:
        return int(args.func(args))
    except (InputError, ValueError) as error:
        print(f"{where}: error: {error}", file=sys.stderr)
        return 2
    except _FigureError as error:
        print(f"{where}: error: {error}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): stop quietly.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1
    except KeyboardInterrupt:
        print(f"\n{where}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
