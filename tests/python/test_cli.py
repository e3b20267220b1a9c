"""The ``onlinekf`` command line (onlinekf.cli) and the import-time contract.

Expected values: the PNG file signature, matplotlib reading the image back,
numpy statistics of a monte_carlo() run with the paper's Fig. 1 / Fig. 2
settings (T_init = 20, lambda = 1, beta = 1, 2, 3 and p = 4, typed in from the
paper), ln(t)^k computed in the test, OnlinePredictor.predict_sequence on
the CSV data parsed with Python's float(), and for the Section VI figures
monte_carlo() runs with the settings the commands document and the LQR gain
from scipy's control DARE.
"""

from __future__ import annotations

import io
import math
import re
import subprocess
import sys

import numpy as np
import pytest

import support

import onlinekf
from onlinekf import cli

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
BETA = "\u03b2"


def _check_png(path):
    data = path.read_bytes()
    assert len(data) > 1000
    assert data[:8] == PNG_SIGNATURE
    import matplotlib.image

    image = matplotlib.image.imread(str(path))
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100
    assert image.shape[2] in (3, 4)
    assert float(np.std(image[..., :3])) > 0.01  # not a blank canvas


def _split_cells(line: str) -> list[str]:
    return re.split(r"\s{2,}", line.strip())


def _parse_pm(cell: str) -> tuple[float, float]:
    mean, std = cell.split(" \u00b1 ")
    return float(mean), float(std)


def _within_rounding(printed: float, exact: float, decimals: int) -> bool:
    return abs(printed - exact) <= 0.5 * 10.0**-decimals + 1e-9 * max(1.0, abs(exact))


def _within_significant(printed: float, exact: float, digits: int) -> bool:
    if exact == 0:
        return printed == 0
    ulp = 10.0 ** (math.floor(math.log10(abs(exact))) - (digits - 1))
    return abs(printed - exact) <= 0.5 * ulp * (1 + 1e-9)


# ---------------------------------------------------------------------------
# figure1 / figure2


def test_figure1_writes_png_and_prints_the_regret_table(tmp_path, capsys):
    out = tmp_path / "f1.png"
    assert cli.main(["figure1", "--runs", "20", "--n-steps", "200", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    _check_png(out)
    assert f"wrote {out}" in captured.err
    lines = captured.out.strip("\n").splitlines()
    assert lines[0].startswith("Fig. 1")
    header = _split_cells(lines[1])
    names = [f"{BETA}=1", f"{BETA}=2", f"{BETA}=3", "p=4"]
    assert header == ["t", *names]
    rows = [_split_cells(line) for line in lines[2:]]
    # Default checkpoints for 200 steps: 50, 100, 200.
    assert [int(r[0]) for r in rows] == [50, 100, 200]
    # The same experiment, computed here: the paper's Fig. 1 predictors.
    predictors = {f"{BETA}={b}": {"beta": float(b), "lam": 1.0, "t_init": 20} for b in (1, 2, 3)}
    predictors["p=4"] = {"past_horizon": 4, "lam": 1.0, "t_init": 20}
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 200, 20, predictors, seed=0)
    for row in rows:
        t = int(row[0])
        assert len(row) == 5
        for name, cell in zip(names, row[1:]):
            mean, std = _parse_pm(cell)
            column = res.regret[name][:, t - 1 - 20]  # regret after t observations
            assert _within_rounding(mean, column.mean(), 1), (t, name, mean, column.mean())
            assert _within_rounding(std, column.std(ddof=1), 1), (t, name, std)


def test_figure2_writes_png_and_prints_the_normalized_table(tmp_path, capsys):
    out = tmp_path / "f2.png"
    assert cli.main(["figure2", "--runs", "20", "--n-steps", "200", "--out", str(out), "--seed", "3"]) == 0
    captured = capsys.readouterr()
    _check_png(out)
    lines = captured.out.strip("\n").splitlines()
    assert lines[0].startswith("Fig. 2")
    assert _split_cells(lines[1]) == ["t", "R_t", *(f"R_t/log^{k} t" for k in (1, 2, 3, 4))]
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 200, 20, {"b2": {"beta": 2.0, "lam": 1.0, "t_init": 20}}, seed=3)
    rows = [_split_cells(line) for line in lines[2:]]
    assert [int(r[0]) for r in rows] == [50, 100, 200]
    for row in rows:
        t = int(row[0])
        mean = res.regret["b2"][:, t - 1 - 20].mean()
        assert _within_rounding(float(row[1]), mean, 1)
        for k, cell in zip((1, 2, 3, 4), row[2:]):
            assert _within_significant(float(cell), mean / math.log(t) ** k, 4), (t, k, cell)


@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (["figure1", "--runs", "0"], 2),
        (["figure1", "--n-steps", "-5"], 2),
        (["figure1", "--runs", "two"], 2),
        (["figure2", "--seed", "-1"], 2),
        (["figure1", "--runs", "2", "--n-steps", "30", "--out", "OUT.unknownext"], 2),
        (["figure1", "--runs", "2", "--n-steps", "30", "--out", "NODIR/sub/f.png"], 1),
        (["nosuchcommand"], 2),
        ([], 2),
    ],
)
def test_figure_argument_errors(tmp_path, capsys, argv, code):
    argv = [a.replace("OUT", str(tmp_path / "f")).replace("NODIR", str(tmp_path / "missing")) for a in argv]
    assert cli.main(argv) == code
    captured = capsys.readouterr()
    assert "error" in captured.err
    assert not (tmp_path / "missing").exists()


# ---------------------------------------------------------------------------
# figure-fstep / figure-inputs (Section VI)


def _sections(text: str) -> dict[str, list[list[str]]]:
    """Split the CLI output into its tables: title line -> rows of cells."""
    sections: dict[str, list[list[str]]] = {}
    current = None
    for line in text.strip("\n").splitlines():
        if line.endswith(":") or line.endswith("):"):
            current = line
            sections[current] = []
        elif current is not None:
            sections[current].append(_split_cells(line))
    return sections


def _check_summed_table(rows, names, res, decimals=1, slack=0.0):
    assert rows[0] == ["t", *names]
    checked = 0
    for row in rows[1:]:
        t = int(row[0])
        for name, cell in zip(names, row[1:]):
            mean, std = _parse_pm(cell)
            column = res.regret[name][:, t - 1 - res.t_init[name]]
            assert abs(mean - column.mean()) <= 0.5 * 10.0**-decimals + 1e-9 + slack * abs(column.mean()), (t, name)
            assert abs(std - column.std(ddof=1)) <= 0.5 * 10.0**-decimals + 1e-9 + slack * abs(column.std(ddof=1))
            checked += 1
    return checked


def test_figure_fstep_writes_png_and_prints_summed_and_per_step_regret(tmp_path, capsys):
    out = tmp_path / "fstep.png"
    argv = ["figure-fstep", "--runs", "12", "--n-steps", "200", "--seed", "2", "--out", str(out)]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    _check_png(out)
    assert f"wrote {out}" in captured.err
    lines = captured.out.splitlines()
    assert lines[0].startswith("f-step-ahead prediction") and "Section V system" in lines[0]
    # Defaults: f = 2, beta = 2 and the constant p = 4 of the paper, T_init = 20, lambda = 1.
    names = [f"{BETA}=2", "p=4"]
    predictors = {
        names[0]: {"horizon": 2, "beta": 2.0, "lam": 1.0, "t_init": 20},
        names[1]: {"horizon": 2, "past_horizon": 4, "lam": 1.0, "t_init": 20},
    }
    res = onlinekf.monte_carlo(onlinekf.paper_system(), 200, 12, predictors, seed=2)
    tables = _sections(captured.out)
    summed = tables["Summed over j = 0 .. 2 (mean \u00b1 std over runs):"]
    assert [int(r[0]) for r in summed[1:]] == [50, 100, 200]
    assert _check_summed_table(summed, names, res) == 6
    steps = tables["Per step j (mean over runs):"]
    assert steps[0] == ["t", *(f"{n} j={j}" for n in names for j in range(3))]
    for row in steps[1:]:
        t = int(row[0])
        cells = iter(row[1:])
        for name in names:
            for j in range(3):
                mean = res.regret_by_step[name][j][:, t - 1 - 20].mean()
                assert _within_rounding(float(next(cells)), mean, 1), (t, name, j)


def test_figure_fstep_other_system_and_options(tmp_path, capsys):
    out = tmp_path / "fstep.svg"
    argv = ["figure-fstep", "--runs", "6", "--n-steps", "120", "--system", "stable", "--horizon", "1",
            "--beta", "1.5", "--past-horizon", "2", "--threads", "1", "--out", str(out)]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    assert out.read_bytes().lstrip().startswith(b"<?xml")
    assert "stable two-output system" in captured.out.splitlines()[0]
    # The system stated in the command's help, typed in here.
    A = np.array([[0.8, 0.3, 0.0], [-0.2, 0.7, 0.1], [0.0, 0.1, 0.5]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    system = onlinekf.LinearSystem(A, C, 0.5 * np.eye(3), 0.3 * np.eye(2))
    names = [f"{BETA}=1.5", "p=2"]
    predictors = {
        names[0]: {"horizon": 1, "beta": 1.5, "t_init": 20},
        names[1]: {"horizon": 1, "past_horizon": 2, "t_init": 20},
    }
    res = onlinekf.monte_carlo(system, 120, 6, predictors, seed=0)
    summed = _sections(captured.out)["Summed over j = 0 .. 1 (mean \u00b1 std over runs):"]
    assert _check_summed_table(summed, names, res) == 6  # checkpoints 50, 100, 120


def test_figure_inputs_writes_png_and_prints_open_and_closed_loop_tables(tmp_path, capsys):
    out = tmp_path / "inputs.png"
    argv = ["figure-inputs", "--runs", "10", "--n-steps", "200", "--seed", "4", "--excitation", "0.5", "--out", str(out)]
    assert cli.main(argv) == 0
    captured = capsys.readouterr()
    _check_png(out)
    lines = captured.out.splitlines()
    assert lines[0].startswith("Prediction with inputs") and "B = [0; 0; 1]" in lines[0]
    # The closed loop's gain: LQR with Q_c = I, R_c = 1 from scipy's control DARE.
    A, B = support.PAPER_A, support.PAPER_B
    L = support.lqr_gain(A, B, np.eye(3), np.eye(1))
    printed = re.search(r"L = \[([^\]]*)\]", lines[1]).group(1)
    np.testing.assert_allclose([float(v) for v in printed.split(",")], L[0], atol=5e-5)
    rho = float(re.search(r"rho\(A - B L\) = ([0-9.]+)", lines[1]).group(1))
    assert abs(rho - max(abs(np.linalg.eigvals(A - B @ L)))) <= 5e-5 and rho < 1
    names = [f"inputs {BETA}=2", f"outputs only {BETA}=2"]
    predictors = {
        names[0]: {"kind": "input", "beta": 2.0, "lam": 1.0, "t_init": 20},
        names[1]: {"beta": 2.0, "lam": 1.0, "t_init": 20},
    }
    system = support.paper_with_input()
    tables = _sections(captured.out)
    for title, kwargs in (
        ("Open loop, regret R_t (mean \u00b1 std over runs)", {"inputs": "open_loop"}),
        ("Closed loop, regret R_t (mean \u00b1 std over runs)", {"inputs": "closed_loop", "feedback": L}),
    ):
        # The command's L comes from onlinekf.solve_dare, this one from scipy:
        # they agree to ~1e-15, so the regrets agree to far below the printed
        # rounding (slack 1e-9 relative).
        res = onlinekf.monte_carlo(system, 200, 10, predictors, seed=4, excitation=0.5, **kwargs)
        assert _check_summed_table(tables[title + ":"], names, res, slack=1e-9) == 6


@pytest.mark.parametrize(
    ("argv", "code"),
    [
        (["figure-fstep", "--horizon", "-1"], 2),
        (["figure-fstep", "--beta", "0"], 2),
        (["figure-fstep", "--beta", "nan"], 2),
        (["figure-fstep", "--past-horizon", "0"], 2),
        (["figure-fstep", "--system", "mars"], 2),
        # p + f must be < T_init = 20: the experiment refuses it before running.
        (["figure-fstep", "--runs", "2", "--n-steps", "30", "--past-horizon", "18", "--horizon", "2", "--out", "OUT.png"], 2),
        (["figure-inputs", "--excitation", "-1"], 2),
        (["figure-inputs", "--excitation", "inf"], 2),
        (["figure-inputs", "--runs", "2", "--n-steps", "30", "--out", "NODIR/f.png"], 1),
    ],
)
def test_section_vi_figure_argument_errors(tmp_path, capsys, argv, code):
    argv = [a.replace("OUT", str(tmp_path / "f")).replace("NODIR", str(tmp_path / "missing")) for a in argv]
    assert cli.main(argv) == code
    captured = capsys.readouterr()
    assert "error" in captured.err and captured.out == ""
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------
# predict


def _write_csv(path, Y, header=None, delimiter=","):
    with open(path, "w", encoding="utf-8", newline="") as f:
        if header:
            f.write(delimiter.join(header) + "\n")
        for row in Y:
            f.write(delimiter.join(repr(float(v)) for v in row) + "\n")


def _parse_predictions(text, m, delimiter=","):
    rows = []
    for line in text.split("\n")[:-1]:  # output ends with a newline
        fields = line.split(delimiter)
        assert len(fields) == m, line
        if all(f == "" for f in fields):
            rows.append([np.nan] * m)
        else:
            rows.append([float(f) for f in fields])
    return np.array(rows, dtype=np.float64).reshape(-1, m)


def test_predict_round_trip_one_output(tmp_path, capsys):
    Y = onlinekf.paper_system().simulate(120, seed=4)
    path = tmp_path / "obs.csv"
    _write_csv(path, Y)
    assert cli.main(["predict", str(path)]) == 0
    out = capsys.readouterr().out
    expected = onlinekf.OnlinePredictor(1).predict_sequence(Y)  # defaults: beta 2, lam 1, auto
    t_init = onlinekf.OnlinePredictor(1).t_init
    lines = out.split("\n")[:-1]
    assert len(lines) == 120
    # Warm-up rows are empty lines (one output: no delimiter).
    assert lines[:t_init] == [""] * t_init
    assert all(lines[t_init:])
    got = _parse_predictions(out, 1)
    assert np.array_equal(got, expected, equal_nan=True)  # full precision round trip


def test_predict_round_trip_with_header_options_and_delimiter(tmp_path, capsys):
    A = np.array([[0.8, 0.3, 0.0], [-0.2, 0.7, 0.1], [0.0, 0.1, 0.5]])
    C = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    Y = onlinekf.LinearSystem(A, C, 0.5 * np.eye(3), 0.3 * np.eye(2)).simulate(150, seed=5)
    for delimiter, flag in ((";", ";"), ("\t", "\\t")):
        path = tmp_path / "obs2.csv"
        _write_csv(path, Y, header=["first", "second"], delimiter=delimiter)
        argv = ["predict", str(path), "--beta", "1", "--lam", "0.5", "--t-init", "20", "--method", "square_root", "--delimiter", flag]
        assert cli.main(argv) == 0
        out = capsys.readouterr().out
        first, rest = out.split("\n", 1)
        assert first == delimiter.join(["first", "second"])
        expected = onlinekf.OnlinePredictor(2, beta=1.0, lam=0.5, t_init=20, method="square_root").predict_sequence(Y)
        assert rest.split("\n")[:20] == [delimiter] * 20
        assert np.array_equal(_parse_predictions(rest, 2, delimiter), expected, equal_nan=True)
    # --past-horizon
    path = tmp_path / "obs3.csv"
    _write_csv(path, Y)
    assert cli.main(["predict", str(path), "--past-horizon", "3", "--t-init", "10"]) == 0
    expected = onlinekf.OnlinePredictor(2, past_horizon=3, t_init=10).predict_sequence(Y)
    assert np.array_equal(_parse_predictions(capsys.readouterr().out, 2), expected, equal_nan=True)


def test_predict_with_betas_writes_the_aggregated_predictions(tmp_path, capsys):
    Y = onlinekf.stable_two_output_system().simulate(200, seed=6)
    path = tmp_path / "obs.csv"
    _write_csv(path, Y)
    assert cli.main(["predict", str(path), "--betas", "0.5,1,3", "--t-init", "20", "--lam", "0.5"]) == 0
    expected = onlinekf.AggregatedPredictor(2, betas=(0.5, 1.0, 3.0), t_init=20, lam=0.5).predict_sequence(Y)
    out = capsys.readouterr().out
    assert out.split("\n")[:20] == [","] * 20
    assert np.array_equal(_parse_predictions(out, 2), expected, equal_nan=True)
    # Not the one-beta predictor: the mixture differs from each of its members.
    for beta in (0.5, 1.0, 3.0):
        member = onlinekf.OnlinePredictor(2, beta=beta, t_init=20, lam=0.5).predict_sequence(Y)
        assert not np.array_equal(member[20:], expected[20:])


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--betas", "1,x"], "--betas: must be comma-separated numbers"), (["--betas", ""], "--betas"),
     (["--betas", "1,-2"], "betas[1] must be positive"), (["--betas", "1,2", "--beta", "3"], "--betas replaces"),
     (["--betas", "1,2", "--past-horizon", "3"], "--betas replaces")],
)
def test_predict_with_bad_betas_exits_2_naming_them(tmp_path, capsys, extra, message):
    path = tmp_path / "obs.csv"
    _write_csv(path, np.arange(40.0)[:, None])
    assert cli.main(["predict", str(path), *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and message in captured.err


def test_predict_reads_stdin_and_loose_number_formats(monkeypatch, capsys):
    # Integers, exponents, a leading '+', surrounding spaces, CRLF line ends,
    # a byte order mark and trailing blank lines are all valid input.
    cells = ["1", "+2.5", " -3e-1 ", "4.", "1E2", "0.125", "-7", "8", "9.75", "10", "11", "12", "13", "-14.5", "15"]
    text = "\ufeff" + "\r\n".join(cells) + "\r\n\r\n"
    monkeypatch.setattr(sys, "stdin", io.StringIO(text))
    assert cli.main(["predict", "-", "--past-horizon", "2", "--t-init", "5"]) == 0
    out = capsys.readouterr().out
    Y = np.array([float(c) for c in cells])
    expected = onlinekf.OnlinePredictor(1, past_horizon=2, t_init=5).predict_sequence(Y)
    assert np.array_equal(_parse_predictions(out, 1), expected, equal_nan=True)


MALFORMED = [
    ("ragged", "1,2\n3\n"),
    ("ragged-long", "1,2\n3,4,5\n"),
    ("not-a-number", "1,2\n3,x\n"),
    ("nan", "1,2\n3,nan\n"),
    ("inf", "1,2\ninf,4\n"),
    ("empty-file", ""),
    ("empty-cell", "1,2\n,3\n"),
    ("blank-inside", "1\n\n2\n"),
    ("header-only", "a,b\n"),
    ("second-header", "a,b\nc,d\n"),
]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("1,2\n3\n", "row 2: 1 fields, expected 2 (ragged rows)"),
        ("a,b\n1,2\n3,4,5\n", "row 3: 3 fields, expected 2 (ragged rows)"),
        ("a,b\n1,2,3\n", "row 2: 3 fields, expected 2 (ragged rows)"),
        ("1,2\n3,x\n", "row 2, column 2: 'x' is not a number"),
        ("a,b\nc,d\n", "row 2, column 1: 'c' is not a number"),
        ("1,2\n,3\n", "row 2, column 1: empty cell"),
        ("1,2\n3,nan\n", "row 2, column 2: nan is not finite"),
        ("1\n\n2\n", "row 2: blank line inside the data"),
        ("", "no data (empty file)"),
        ("a,b\n", "only a header"),
    ],
)
def test_read_observations_names_the_row_and_column(content, message):
    with pytest.raises(cli.InputError, match="^obs.csv: " + re.escape(message)):
        cli.read_observations(io.StringIO(content), "obs.csv")


def test_read_observations_quotes_header_and_blank_tail():
    header, Y = cli.read_observations(io.StringIO('"y 1";y2\r\n"1.5";2\r\n3;-4e1\r\n\r\n  \r\n'), "f", ";")
    assert header == ["y 1", "y2"]
    assert Y.dtype == np.float64 and np.array_equal(Y, [[1.5, 2.0], [3.0, -40.0]])


def test_the_figure_commands_run_the_papers_experiments():
    """The table behind the figure commands, against the settings typed in from the paper."""
    from onlinekf._experiments import figure_experiments

    common = {"lam": 1.0, "t_init": 20}
    (fig1,) = figure_experiments("figure1")
    assert fig1.system == "paper_system" and fig1.inputs is None
    assert fig1.predictors == {**{f"{BETA}={b}": {"beta": float(b), **common} for b in (1, 2, 3)},
                               "p=4": {"past_horizon": 4, **common}}
    (fig2,) = figure_experiments("figure2")
    assert fig2.predictors == {f"{BETA}=2": {"beta": 2.0, **common}}
    (fstep,) = figure_experiments("figure-fstep", beta=1.5, horizon=1, past_horizon=2, system="stable")
    assert fstep.system == "stable_two_output_system"
    assert fstep.predictors == {f"{BETA}=1.5": {"beta": 1.5, "horizon": 1, **common},
                                "p=2": {"past_horizon": 2, "horizon": 1, **common}}
    open_loop, closed_loop = figure_experiments("figure-inputs")
    assert (open_loop.inputs, closed_loop.inputs) == ("open_loop", "closed_loop")
    assert open_loop.system == closed_loop.system == "paper_system_with_input"
    assert closed_loop.predictors == {f"inputs {BETA}=2": {"kind": "input", "beta": 2.0, **common},
                                      f"outputs only {BETA}=2": {"beta": 2.0, **common}}


@pytest.mark.parametrize(("label", "content"), MALFORMED, ids=[m[0] for m in MALFORMED])
def test_predict_malformed_csv_exits_2_with_one_line(tmp_path, capsys, label, content):
    path = tmp_path / f"{label}.csv"
    path.write_text(content, encoding="utf-8")
    assert cli.main(["predict", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.endswith("\n") and captured.err.count("\n") == 1, captured.err
    assert str(path) in captured.err
    assert "error" in captured.err


def test_predict_missing_and_non_utf8_files_exit_2(tmp_path, capsys):
    missing = tmp_path / "missing.csv"
    assert cli.main(["predict", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(missing) in err
    binary = tmp_path / "latin1.csv"
    binary.write_bytes(b"1.0\n\xe9\xff\n")
    assert cli.main(["predict", str(binary)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.count("\n") == 1 and str(binary) in captured.err


@pytest.mark.parametrize(
    "extra",
    [["--beta", "-1"], ["--beta", "nan"], ["--lam", "0"], ["--t-init", "2"], ["--past-horizon", "30", "--t-init", "20"]],
)
def test_predict_invalid_predictor_settings_exit_2(tmp_path, capsys, extra):
    path = tmp_path / "obs.csv"
    _write_csv(path, np.arange(40.0)[:, None])
    assert cli.main(["predict", str(path), *extra]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1 and "error" in captured.err


def test_predict_through_a_subprocess(tmp_path, subprocess_env, capsys):
    Y = onlinekf.paper_system().simulate(80, seed=6)
    path = tmp_path / "obs.csv"
    _write_csv(path, np.hstack([Y, 0.5 * Y + 1.0]), header=["y1", "y2"])
    proc = subprocess.run(
        [sys.executable, "-m", "onlinekf", "predict", str(path), "--t-init", "20", "--beta", "1"],
        capture_output=True,
        text=True,
        env=subprocess_env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    header, rest = proc.stdout.split("\n", 1)
    assert header == "y1,y2"
    expected = onlinekf.OnlinePredictor(2, beta=1.0, t_init=20).predict_sequence(np.hstack([Y, 0.5 * Y + 1.0]))
    assert np.array_equal(_parse_predictions(rest, 2), expected, equal_nan=True)
    # The same through main() in-process.
    assert cli.main(["predict", str(path), "--t-init", "20", "--beta", "1"]) == 0
    assert capsys.readouterr().out == proc.stdout
    # A malformed file: the process exits with status 2 and one stderr line.
    bad = tmp_path / "bad.csv"
    bad.write_text("1,2\n3\n", encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-m", "onlinekf", "predict", str(bad)],
        capture_output=True,
        text=True,
        env=subprocess_env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and str(bad) in proc.stderr


# ---------------------------------------------------------------------------
# import-time contract


def test_import_onlinekf_does_not_import_matplotlib(subprocess_env):
    code = (
        "import sys\n"
        "import onlinekf\n"
        "print('after onlinekf', 'matplotlib' in sys.modules)\n"
        "import onlinekf.cli, onlinekf._experiments\n"
        "print('after cli', 'matplotlib' in sys.modules)\n"
        "import onlinekf.plotting\n"
        "print('after plotting', 'matplotlib' in sys.modules)\n"
        "onlinekf.plotting._pyplot()\n"
        "print('after _pyplot', 'matplotlib' in sys.modules)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=subprocess_env, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == [
        "after onlinekf False",
        "after cli False",
        "after plotting False",
        "after _pyplot True",  # the check above has the power to see an import
    ]


def test_version_matches_version_header(capsys):
    # The version string of include/onlinekf/version.hpp, read here with the
    # same regex as pyproject.toml's scikit-build metadata provider.
    from pathlib import Path

    header = Path(__file__).resolve().parents[2] / "include" / "onlinekf" / "version.hpp"
    version = re.search(r'#define ONLINEKF_VERSION_STRING "(?P<value>[^"]+)"', header.read_text()).group("value")
    assert onlinekf.__version__ == version
    assert cli.main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("onlinekf ")
    try:
        from importlib.metadata import version as dist_version

        installed = dist_version("onlinekf")
    except Exception:  # not installed: the CLI falls back to __version__
        installed = version
    assert out.strip() in {f"onlinekf {version}", f"onlinekf {installed}"}


# ---------------------------------------------------------------------------
# predict --time-column


def test_predict_time_column_by_name_or_number_is_copied_to_the_output(tmp_path, capsys):
    Y = onlinekf.stable_two_output_system().simulate(80, seed=11)
    stamps = [f"2024-01-{1 + k // 24:02d}T{k % 24:02d}:00" for k in range(80)]
    expected = onlinekf.OnlinePredictor(2, t_init=20).predict_sequence(Y)
    path = tmp_path / "timed.csv"
    # The time column in the middle, a quoted stamp holding the delimiter on the first row.
    rows = [f'{a!r},"{t}, UTC",{b!r}' if k == 0 else f"{a!r},{t},{b!r}"
            for k, (t, (a, b)) in enumerate(zip(stamps, Y.tolist()))]
    path.write_text("north,when,south\n" + "\n".join(rows) + "\n", encoding="utf-8")
    for column in ("when", "2"):
        assert cli.main(["predict", str(path), "--t-init", "20", "--time-column", column]) == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[0] == "when,north,south"  # the time column first, as in every row
        assert lines[1] == '"2024-01-01T00:00, UTC",,'  # warm-up: the stamp, empty fields (csv quoting)
        assert [line.split(",")[0] for line in lines[2:]] == stamps[1:]
        assert lines[20] == stamps[19] + ",,"  # the last warm-up row (t_init = 20)
        got = np.array([[float(v) for v in line.split(",")[1:]] for line in lines[21:]])
        assert np.array_equal(got, expected[20:])  # the numbers of the file without the column


@pytest.mark.parametrize(("content", "column", "message"), [
    ("t,y\na,1\nb,x\n", "t", r"row 3, column 2: 'x' is not a number"),
    ("t,y\na,1\nb,2,3\n", "t", r"row 3: 3 fields, expected 2 \(ragged rows\)"),
    ("t,y\na,1\nb\n", "1", r"row 3: 1 fields, expected 2 \(ragged rows\)"),
    ("t,y\na,1\nb,inf\n", "t", r"row 3, column 2: inf is not finite"),
    ("t,y\na,1\n", "time", r"--time-column 'time': no such column \(the first line has 2 fields: 't', 'y'\)"),
    ("a,1\n", "3", r"--time-column '3': no such column"),
    ("t\na\n", "t", r"--time-column 't': no column of observations is left"),
])
def test_predict_time_column_errors_name_the_file_row_and_column(tmp_path, capsys, content, column, message):
    path = tmp_path / "bad.csv"
    path.write_text(content, encoding="utf-8")
    assert cli.main(["predict", str(path), "--time-column", column]) == 2
    err = capsys.readouterr().err
    assert re.search(r"^onlinekf predict: error: .*bad\.csv: " + message, err), err
