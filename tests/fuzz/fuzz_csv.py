"""Atheris (libFuzzer for Python) harness for the CLI's CSV reader.

Feeds arbitrary input to ``onlinekf.cli.read_observations`` and checks its
contract: it either returns ``(header, observations)`` with ``observations``
a finite float64 array of shape ``(N, m)``, ``N, m >= 1``, and ``header``
``None`` or ``m`` strings, or raises ``InputError`` whose message starts with
the file label.  Anything else (another exception, a wrong result) is a
finding: the harness lets it escape and atheris stops with a crash file.

An input is the raw content of an observations file (so the seed corpus
tests/fuzz/corpus_csv/ is plain CSV).  Each input is read:
  * with the delimiter ``,`` and with each of the first three other distinct
    characters of the text that the CLI's ``--delimiter`` accepts
    (``cli._delimiter``), so that a mutation which inserts an odd character
    (a NUL, a quote, a Unicode line separator...) also tries it as the
    delimiter;
  * both as raw bytes decoded the way ``onlinekf predict`` opens a file
    (UTF-8 with an optional BOM, ``newline=""``), where ``UnicodeDecodeError``
    is allowed too, because ``_cmd_predict`` turns it into an ``InputError``
    around this very call; and as a ``str`` (a StringIO of the bytes decoded
    with ``surrogateescape``, so lone surrogates occur too), where only
    ``InputError`` is allowed.

Run: ``tests/fuzz/run_fuzz.sh`` (or ``python tests/fuzz/fuzz_csv.py
[libFuzzer flags] CORPUS_DIR...``).  The interpreter must have ``atheris``
and ``onlinekf`` importable.  ``ONLINEKF_FUZZ_CLI_SOURCE=/path/to/cli.py``
fuzzes that file instead of the installed ``onlinekf.cli`` (cli.py imports
only the standard library and numpy at module level).
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import os
import sys

import atheris
import numpy as np

LABEL = "<fuzz>"


def _load_cli():
    """Import the CLI module, and only it, under atheris' instrumentation."""
    source = os.environ.get("ONLINEKF_FUZZ_CLI_SOURCE")
    if source:
        # Imported as the top-level module of that name (a file outside the
        # package: cli.py has no module-level relative import).
        directory, file_name = os.path.split(os.path.abspath(source))
        name = os.path.splitext(file_name)[0]
        sys.path.insert(0, directory)
        with atheris.instrument_imports(include=[name]):
            module = importlib.import_module(name)
        del sys.path[0]
    else:
        import onlinekf  # noqa: F401  (the package, _core and numpy: not instrumented)

        with atheris.instrument_imports(include=["onlinekf.cli"]):
            from onlinekf import cli as module
    print(f"fuzz_csv.py: fuzzing read_observations of {module.__file__}", file=sys.stderr)
    return module


cli = _load_cli()


def _delimiters(text: str) -> list[str]:
    """``,`` and the first three other characters of text the CLI accepts."""
    found = [","]
    for char in dict.fromkeys(text):
        if len(found) == 4:
            break
        if char == ",":
            continue
        try:
            found.append(cli._delimiter(char))
        except argparse.ArgumentTypeError:
            pass
    return found


def check_one(text_or_bytes: str | bytes, delimiter: str) -> None:
    """Run read_observations on one input and check its contract."""
    if isinstance(text_or_bytes, str):
        stream = io.StringIO(text_or_bytes, newline="")
        allowed: tuple[type[BaseException], ...] = (cli.InputError,)
    else:
        stream = io.TextIOWrapper(io.BytesIO(text_or_bytes), encoding="utf-8-sig", newline="")
        allowed = (cli.InputError, UnicodeDecodeError)
    try:
        header, observations = cli.read_observations(stream, LABEL, delimiter)
    except allowed as error:
        if isinstance(error, cli.InputError) and not str(error).startswith(LABEL + ": "):
            raise AssertionError(f"InputError message does not name the file: {error!r}") from error
        return
    if not isinstance(observations, np.ndarray):
        raise AssertionError(f"observations is a {type(observations)!r}, not an ndarray")
    if observations.dtype != np.float64 or observations.ndim != 2:
        raise AssertionError(f"observations: dtype {observations.dtype}, ndim {observations.ndim}")
    n_rows, width = observations.shape
    if n_rows < 1 or width < 1:
        raise AssertionError(f"observations has shape {observations.shape}")
    if not np.isfinite(observations).all():
        raise AssertionError("observations has a non-finite entry")
    if header is not None:
        if not isinstance(header, list) or not all(isinstance(h, str) for h in header):
            raise AssertionError(f"header is not a list of str: {header!r}")
        if len(header) != width:
            raise AssertionError(f"header has {len(header)} fields for {width} columns")


def test_one_input(data: bytes) -> None:
    """The atheris entry point."""
    text = data.decode("utf-8", "surrogateescape")
    for delimiter in _delimiters(text):
        check_one(data, delimiter)
        check_one(text, delimiter)


def main() -> None:
    """Hand sys.argv (libFuzzer flags, corpus directories) to atheris."""
    atheris.Setup(sys.argv, test_one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
