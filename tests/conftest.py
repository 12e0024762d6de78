"""Suite-wide options.

``--cpu-hogs N`` runs the suite on a busy machine: N CPU-bound processes (a busy loop)
run from the start of the session to its end, and are killed by PID afterwards (they also end by themselves
once their parent, pytest, is gone). With one per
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
# CPU-bound, and gone within a fraction of a second once pytest is (a SIGTERM skips pytest_unconfigure: session 9
# found two hogs still spinning after a run was stopped that way)
HOG = "import os\np = os.getppid()\ni = 0\nwhile i % 1000000 or os.getppid() == p:\n    i += 1\n"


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
    config.stash[_HOGS] = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(n)]


def pytest_unconfigure(config: pytest.Config) -> None:
    for hog in config.stash.get(_HOGS, []):
        hog.kill()
        hog.wait(timeout=10)
