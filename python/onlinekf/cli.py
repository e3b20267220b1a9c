"""Command line interface ``onlinekf`` (also ``python -m onlinekf``): argument parsing and dispatch
to the figures' experiments (``_experiments.figure_experiments``) and to the CSV predictor.  Imports
only the standard library and numpy at module level (tests/fuzz/fuzz_csv.py fuzzes the CSV reader)."""

from __future__ import annotations

import argparse
import contextlib
import csv
import math
import os
import sys
import warnings
from collections.abc import Sequence
from typing import IO, Any

import numpy as np

__all__ = ["build_parser", "main", "read_observations", "read_table"]

_PROG = "onlinekf"
_AUTO_PROGRESS_WORK = 200_000  # runs * n_steps from which progress is shown
_PM = "\u00b1"


class InputError(Exception):
    """A malformed observations file; the message names the file and row."""


class _FigureError(Exception):
    """The figure cannot be written (exit code 1, as without matplotlib)."""


def _delimiter(text: str) -> str:
    r"""Parse ``--delimiter``: one character; ``\t`` or ``tab`` mean a tab."""
    if text in ("\\t", "tab", "TAB"):
        return "\t"
    if len(text) != 1:
        raise argparse.ArgumentTypeError(f"must be a single character (or \\t), got {text!r}")
    if text in '\r\n"' or text.isalnum() or text in ".+-_":
        raise argparse.ArgumentTypeError(f"{text!r} cannot separate numbers")
    return text


def _betas(text: str) -> list[float]:
    """Parse ``--betas``: comma-separated numbers (their values are checked by the library)."""
    try:
        return [float(b) for b in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers, e.g. 0.5,1,2,4, got {text!r}") from None


_COMMANDS = {  # name: (summary, default figure file, description)
    "figure1": ("Fig. 1: regret (mean +- std over runs) of past horizons beta ln t, beta = 1, 2, 3, and p = 4 on "
                "the Section V system", "fig1.png", ""),
    "figure2": ("Fig. 2: regret of beta = 2 normalized by log^k t, k = 1 .. 4", "fig2.png", ""),
    "figure-fstep": ("Section VI: per-step and summed regret of the f-step predictor, beta ln t vs a constant p",
                     "fig_fstep.png", """
Section VI, "f-steps ahead predictor": y_k ... y_(k+f) regressed on the past p outputs, regret
eq. (4) with Y_k = [y_k; ...; y_(k+f)] against the Kalman forecast C A^j x^_k, per step j and
summed, for p = ceil(beta ln T) and a short constant p.  Systems: paper = the Section V system
(A = [[1, 1, 0], [0, 1, 1], [0, 0, 0.9]], C = [1, 0, 0], Q = I, R = 1); stable = A = [[0.8, 0.3,
0], [-0.2, 0.7, 0.1], [0, 0.1, 0.5]], C = [[1, 0, 0], [0, 1, 1]], Q = 0.5 I, R = 0.3 I."""),
    "figure-inputs": ("Section VI: regret with inputs vs output-only, open-loop and closed-loop", "fig_inputs.png", """
Section VI, "Prediction with inputs": the Section V system driven through B = [0; 0; 1], the
predictor with inputs and the output-only one against the Kalman filter, in open loop (u_k
white, of standard deviation excitation) and closed loop (u_k = -L x^_k + excitation * xi_k,
L the LQR gain of Q_c = I, R_c = 1).  One regret table and one log-log panel per loop."""),
    "predict": ("one-step-ahead predictions for a CSV of observations", None, """\
Write the one-step-ahead predictions of the online predictor (with --betas an
onlinekf.AggregatedPredictor mixing one predictor per beta) for a CSV file to stdout.

Input ('-': stdin): one row per time step, one numeric column per output (and with
--time-column one of time stamps, any text); a header line (no field a number) is echoed.
Ragged rows, empty or non-numeric cells, NaN or Inf: a one-line error naming the row, exit 2.
Output: row k predicts y_k from rows 0 .. k-1 (shortest round-trip repr) in the input's
delimiter, the t_init warm-up rows empty (",," for three outputs), the time stamp first.
"""),
}
_FIGURE = [  # the options of every figure command: (flags, type, default, help)
    ("--runs", int, 1000, "Monte Carlo runs (default: 1000)"),
    ("--n-steps", int, 1000, "time steps N per run (default: 1000)"),
    ("--seed", int, 0, "base seed (default: 0)"),
    ("--threads", int, None, "worker threads (default: all cores)"),
    ("--out", str, "{out}", "figure file; the format follows the extension (default: {out})"),
    ("--progress", argparse.BooleanOptionalAction, None,
     f"show progress on stderr (default: when runs * n_steps >= {_AUTO_PROGRESS_WORK})")]
#: The options of each command beyond the common ones.
_OPTIONS: dict[str, list[tuple[str, Any, Any, str]]] = {
    "figure-fstep": [
        ("--horizon", int, 2, "future horizon f: predictions of y_k ... y_{k+f} (default: 2)"),
        ("--beta", float, 2.0, "past horizon p = ceil(beta ln T) of the learning predictor (default: 2)"),
        ("--past-horizon", int, 4, "the constant past horizon of the baseline (default: 4, the paper's p = 4)"),
        ("--system", ("paper", "stable"), "paper", "the Section V system or a stable two-output one (default: paper)")],
    "figure-inputs": [
        ("--beta", float, 2.0, "past horizon p = ceil(beta ln T) of both predictors (default: 2)"),
        ("--excitation", float, 1.0, "standard deviation of the open-loop input and closed-loop noise (default: 1)")],
    "predict": [
        ("observations", str, None, "CSV file of observations, '-' for stdin"),
        ("--beta", float, None, "past horizon p = ceil(beta ln T) per epoch (default: 2)"),
        ("--betas", _betas, None, "no beta to choose: mix one predictor per beta of this comma-separated list, e.g. "
                                  "0.5,1,2,4 (onlinekf.AggregatedPredictor); not with --beta or --past-horizon"),
        ("--lam", float, 1.0, "ridge regularization lambda (default: 1)"),
        ("--t-init", int, None, "warm-up length T_init (default: ceil(2 beta ln 2 beta), raised until p fits)"),
        ("--past-horizon", int, None, "constant past horizon p instead of beta ln T"),
        ("--method", ("auto", "square_root", "sherman_morrison"), "auto", "the rank-one update (default: auto)"),
        ("--delimiter", _delimiter, ",", "field separator of input and output, one character; \\t: a tab (default: ,)"),
        ("--time-column", str, None, "a column of time stamps (any text), by header name or 1-based number: "
                                     "not an observation, copied to the first output column (default: none)")],
}


def build_parser() -> argparse.ArgumentParser:
    """The ``onlinekf`` argument parser: subcommands figure1, figure2, figure-fstep,
    figure-inputs and predict, each setting ``func`` to its handler.  Values are checked
    where they are used (the C++ library), so an invalid one exits with status 2."""
    from . import __version__

    parser = argparse.ArgumentParser(prog=_PROG, description=(
        "Online learning of the Kalman filter with logarithmic regret (Tsiamis & Pappas): "
        "reproduce the paper's figures or predict a CSV of observations."))
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="command", title="commands", required=True)
    for name, (summary, out, description) in _COMMANDS.items():
        sub = commands.add_parser(name, help=summary, description=description.strip() or summary,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        sub.set_defaults(func=_cmd_figure if out else _cmd_predict)
        for flag, kind, default, text in (_FIGURE if out else []) + _OPTIONS.get(name, []):
            typed = ({"choices": kind} if isinstance(kind, tuple) else {"action": kind}
                     if kind is argparse.BooleanOptionalAction else {"type": kind})
            sub.add_argument(flag, default=out if default == "{out}" else default,
                             help=text.replace("{out}", str(out)), **typed)
    return parser


def _report(args: argparse.Namespace, experiments: list, results: list) -> tuple[list[str], list, str]:
    """The text of a figure command, its panels ((draw(ax), title, y scale) each) and the figure's title."""
    from . import _core, plotting
    from ._experiments import align, lqr_feedback

    size = f"{args.runs} runs x {args.n_steps} steps, T_init = 20, lambda = 1, seed {args.seed}"
    result, runs, mean_std = results[0], f"{args.runs} runs", f"mean {_PM} std over runs"
    regret = (lambda ax: plotting.plot_regret(result, ax=ax), f"Section V system, {runs}", "linear")
    if args.command == "figure1":
        return ([f"Fig. 1 (Tsiamis & Pappas, Section V): regret R_t of Algorithm 1 vs the Kalman filter, {size}; "
                 f"{mean_std}", result.format_table()], [regret], "")
    if args.command == "figure2":
        name, powers = result.names[0], (1, 2, 3, 4)
        lines = [["t", "R_t", *(f"R_t/log^{k} t" for k in powers)]]
        lines += [[str(t), f"{c[name][0]:.1f}", *(f"{c[name][0] / math.log(t) ** k:#.4g}" if t > 1 else "-"
                                                  for k in powers)] for t, c in result.table() if name in c]
        return ([f"Fig. 2 (Tsiamis & Pappas, Section V): mean regret R_t of {name} normalized by log^k t "
                 f"(natural log), {size}", align(lines)],
                [(lambda ax: plotting.plot_normalized_regret(result, name, powers, ax), regret[1], "linear")], "")
    if args.command == "figure-fstep":
        f, label = args.horizon, experiments[0].title
        columns = [(n, j) for n in result.names for j in range(result.horizon[n] + 1)]
        steps = {j: dict(result.table(step=j)) for _, j in columns}
        lines = [["t", *(f"{n} j={j}" for n, j in columns)]]
        lines += [[str(t), *(f"{steps[j][t][n][0]:.1f}" if n in steps[j][t] else "-" for n, j in columns)]
                  for t, _ in result.table()]
        return ([f"f-step-ahead prediction (Tsiamis & Pappas, Section VI): regret of Y_k = [y_k ... y_k+{f}] vs the "
                 f"Kalman forecast C A^j x^_k, {label}, {size}", f"Summed over j = 0 .. {f} ({mean_std}):",
                 result.format_table(), "Per step j (mean over runs):", align(lines)],
                [(regret[0], f"summed over j = 0 .. {f}", "linear"),
                 (lambda ax: plotting.plot_step_regret(result, ax=ax), "per step j", "log")],
                f"f-step-ahead prediction, {label}, {runs}")
    system = _core.paper_system_with_input()
    L = lqr_feedback(system)
    rho = float(max(abs(np.linalg.eigvals(system.A - system.B @ L))))
    lines = [f"Prediction with inputs (Tsiamis & Pappas, Section VI): Section V system, B = [0; 0; 1], excitation "
             f"{args.excitation:g}, {size}", f"Closed loop: u_k = -L x^_k + excitation xi_k, L = "
             f"[{', '.join(f'{v:.4f}' for v in L[0])}] (LQR, Q_c = I, R_c = 1), rho(A - B L) = {rho:.4f}"]
    for e, r in zip(experiments, results):
        lines += [f"{e.title.capitalize()}, regret R_t ({mean_std}):", r.format_table()]
    panels = [(lambda ax, r=r: plotting.plot_regret(r, ax=ax), e.title, "log") for e, r in zip(experiments, results)]
    return (lines, panels, f"Prediction with inputs, Section V system with B = [0; 0; 1], {runs}")


def _cmd_figure(args: argparse.Namespace) -> int:
    """Run one of the figure commands: the experiments, the text, the figure."""
    from ._experiments import StderrProgress, figure_experiments, run_experiment
    from .plotting import _pyplot

    plt = _pyplot()  # fail before a long experiment if the figure could not be saved (ImportError: exit 1)
    from matplotlib.backend_bases import FigureCanvasBase

    extension, supported = os.path.splitext(args.out)[1][1:].lower(), FigureCanvasBase.get_supported_filetypes()
    if extension and extension not in supported:
        raise ValueError(f"--out {args.out!r}: unsupported figure format {extension!r} "
                         f"(supported: {', '.join(sorted(supported))})")
    if not os.path.isdir(os.path.dirname(args.out) or "."):
        raise _FigureError(f"cannot write {args.out!r}: no directory {os.path.dirname(args.out)!r}")
    options = {k: getattr(args, k) for k in ("beta", "horizon", "past_horizon", "system") if hasattr(args, k)}
    experiments = figure_experiments(args.command, **options)
    show = args.runs * args.n_steps >= _AUTO_PROGRESS_WORK if args.progress is None else args.progress
    # Lines on stderr, also when tqdm is installed: a command's output stays plain text.
    results = [run_experiment(e, args.n_steps, args.runs, seed=args.seed, threads=args.threads,
                              progress=StderrProgress() if show else None,
                              excitation=getattr(args, "excitation", 1.0)) for e in experiments]
    lines, panels, title = _report(args, experiments, results)
    print("\n".join(lines), flush=True)
    figure, axes = plt.subplots(1, len(panels), figsize=(6.4 if len(panels) == 1 else 11.0, 4.4),
                                layout="constrained", squeeze=False)
    for ax, (draw, panel_title, yscale) in zip(axes[0], panels):
        draw(ax)
        ax.set(title=panel_title, yscale=yscale)  # log where the curves differ by orders of magnitude
    if title:
        figure.suptitle(title)
    try:
        figure.savefig(args.out, dpi=150)
    except OSError as error:
        raise _FigureError(f"cannot write {args.out!r}: {error}") from None
    finally:
        plt.close(figure)
    print(f"[onlinekf] wrote {args.out}", file=sys.stderr)
    return 0


def _is_number(text: str) -> bool:
    """Whether ``float`` accepts ``text`` (NaN and Inf included)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_observations(stream: IO[str], label: str, delimiter: str = ",") -> tuple[list[str] | None, np.ndarray]:
    """Parse a numeric CSV of observations: ``(header, observations)``, the header fields (when
    none of the first line's fields is a number) or None, and the finite ``(N, m)`` float64
    values.  InputError naming ``label`` and the row for an empty file, a blank line before
    the end, ragged rows, empty or non-numeric cells, or NaN/Inf."""
    header, _, values = read_table(stream, label, delimiter)
    return header, values


def read_table(stream: IO[str], label: str, delimiter: str = ",",
               time_column: str | None = None) -> tuple[list[str] | None, list[str] | None, np.ndarray]:
    """read_observations with an optional column of time stamps (a header field or a 1-based
    number): ``(header, times, observations)``, ``times`` the stripped cells (None without the
    column), the header then the time column's field followed by the others'."""
    lines = stream.read().lstrip("\ufeff").splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    blank = next((k for k, line in enumerate(lines) if not line.strip()), None)
    if blank is not None:
        raise InputError(f"{label}: row {blank + 1}: blank line inside the data")

    def split(part: list[str]) -> list[list[str]]:  # the stripped cells; a quote left open ends with its line
        try:
            return [[cell.strip() for cell in next(csv.reader([line], delimiter=delimiter))] for line in part]
        except csv.Error as error:
            raise InputError(f"{label}: {error}") from None

    cells, time = (split(lines[:1]) or [[]])[0], None
    if time_column is not None:  # the index of --time-column among the first line's cells
        if time_column.isdigit() and 1 <= int(time_column) <= len(cells):  # (a header field is never a number)
            time = int(time_column) - 1
        elif not time_column.isdigit() and time_column in cells:
            time = cells.index(time_column)
        else:
            raise InputError(f"{label}: --time-column {time_column!r}: no such column (the first line has "
                             f"{len(cells)} fields{': ' + ', '.join(map(repr, cells)) if cells else ''})")
        if len(cells) < 2:
            raise InputError(f"{label}: --time-column {time_column!r}: no column of observations is left")
    columns = [i for i in range(len(cells)) if i != time]  # the observations' columns
    header = cells if columns and not any(_is_number(cells[i]) for i in columns) else None
    first = 1 + (header is not None)  # the file row of the first data line
    if len(lines) < first:
        what = "only a header" if header is not None else "no data (empty file)"
        raise InputError(f"{label}: {what}: expected at least one row of numbers")
    if time is None:  # the usual file, read by numpy's parser; the checks below name what it refuses
        with contextlib.suppress(ValueError, TypeError), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            values = np.loadtxt(lines[first - 1:], delimiter=delimiter, quotechar='"', comments=None, ndmin=2)
            if values.shape[1] == len(cells) and np.isfinite(values).all():
                return header, None, values
    data = split(lines[first - 1:])
    ragged = next((k for k, row in enumerate(data) if len(row) != len(cells)), None)
    if ragged is not None:
        raise InputError(f"{label}: row {first + ragged}: {len(data[ragged])} fields, expected {len(cells)} "
                         "(ragged rows)")
    try:  # numpy converts as float() does; on failure the first cell it refuses is named
        values = np.array([[row[i] for i in columns] for row in data], dtype=np.float64)
    except ValueError:
        k, i = next((k, i) for k, row in enumerate(data) for i in columns if not _is_number(row[i]))
        what = f"{data[k][i]!r} is not a number" if data[k][i] else "empty cell"
        raise InputError(f"{label}: row {first + k}, column {i + 1}: {what}") from None
    bad = np.argwhere(~np.isfinite(values))
    if len(bad):
        k, j = bad[0]
        raise InputError(f"{label}: row {first + k}, column {columns[j] + 1}: {values[k, j]} is not finite "
                         "(NaN and Inf are not allowed)")
    if time is not None and header is not None:
        header = [header[time], *(header[i] for i in columns)]
    return header, None if time is None else [row[time] for row in data], values


def _cmd_predict(args: argparse.Namespace) -> int:
    """Run ``onlinekf predict``."""
    from . import _core

    label = "<stdin>" if args.observations == "-" else args.observations
    try:
        with contextlib.nullcontext(sys.stdin) if args.observations == "-" else open(
                label, encoding="utf-8-sig", newline="") as stream:
            header, times, observations = read_table(stream, label, args.delimiter, args.time_column)
    except OSError as error:
        raise InputError(f"{label}: cannot open: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        raise InputError(f"{label}: not UTF-8 text ({error.reason})") from None
    if args.betas is not None and (args.beta is not None or args.past_horizon is not None):
        raise ValueError("--betas replaces --beta and --past-horizon; give one of them")
    m, shared = observations.shape[1], dict(lam=args.lam, t_init=args.t_init, method=args.method)
    if args.betas is not None:
        predictor = _core.AggregatedPredictor(m, betas=args.betas, **shared)
    else:
        predictor = _core.OnlinePredictor(m, beta=2.0 if args.beta is None else args.beta,
                                          past_horizon=args.past_horizon, **shared)
    predictions = predictor.predict_sequence(observations)
    warm_up = min(predictor.t_init, len(predictions))
    rows = [[""] * m] * warm_up + [list(map(repr, row)) for row in predictions[warm_up:].tolist()]
    writer = csv.writer(sys.stdout, delimiter=args.delimiter, lineterminator="\n")
    if header is not None:
        writer.writerow(header)
    if times is None:
        sys.stdout.writelines(args.delimiter.join(row) + "\n" for row in rows)
    else:  # the time stamp first, quoted as the csv module does
        writer.writerows([t, *row] for t, row in zip(times, rows))
    sys.stdout.flush()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``onlinekf`` command line on ``argv`` (default ``sys.argv[1:]``) and return the
    exit status: 0, 1 (no matplotlib, or the figure not written), 2 (invalid arguments or input,
    the message on stderr) or 130 (interrupted)."""
    for stream in (sys.stdout, sys.stderr):  # let β and ± degrade where the encoding lacks them
        try:
            "\u03b2\u00b1".encode(getattr(stream, "encoding", None) or "ascii")
        except (UnicodeEncodeError, LookupError):
            if getattr(stream, "errors", "strict") == "strict" and hasattr(stream, "reconfigure"):
                with contextlib.suppress(ValueError, OSError):
                    stream.reconfigure(errors="replace")
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exit_:  # --help, --version (0) or a usage error (2)
        return int(exit_.code or 0)
    where = f"{_PROG} {args.command}"
    try:
        return int(args.func(args))
    except (InputError, ValueError, _FigureError, ImportError) as error:  # ImportError: no matplotlib
        print(f"{where}: error: {error}", file=sys.stderr)
        return 1 if isinstance(error, (_FigureError, ImportError)) else 2
    except BrokenPipeError:  # the reader went away (e.g. `| head`): stop quietly
        with contextlib.suppress(OSError, ValueError, AttributeError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(f"\n{where}: interrupted", file=sys.stderr)
        return 130
