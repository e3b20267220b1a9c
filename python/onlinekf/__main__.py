"""Run the ``onlinekf`` command line with ``python -m onlinekf``."""

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
