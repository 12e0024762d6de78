"""Suite-wide options.

``--cpu-hogs N`` runs the suite on a busy machine: N CPU-bound processes (``while 1: pass``)
run from the start of the session to its end, and are killed by PID afterwards. With one per
core (``--cpu-hogs 2`` here) it shows that no test depends on the machine being quiet:

    python -m pytest -q --cpu-hogs 2

Under pytest-xdist the hogs are started once, by the controlling process, not once per worker:
N means N on the machine, whatever ``-n`` is.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

_HOGS = pytest.StashKey[list[subprocess.Popen[bytes]]]()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--cpu-hogs", type=int, default=0, metavar="N",
                     help="run N CPU-bound processes for the whole session (a busy machine; N on the machine, "
                          "started once, also under -n)")


def pytest_configure(config: pytest.Config) -> None:
    n = int(config.getoption("--cpu-hogs"))
    if n < 0:
        raise pytest.UsageError(f"--cpu-hogs must be >= 0, got {n}")
    if hasattr(config, "workerinput"):          # an xdist worker: the controller runs the hogs
        n = 0
    config.stash[_HOGS] = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n)]


def pytest_unconfigure(config: pytest.Config) -> None:
    for hog in config.stash.get(_HOGS, []):
        hog.kill()
        hog.wait(timeout=10)
