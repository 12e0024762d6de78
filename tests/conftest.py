"""Suite-wide options.

``--cpu-hogs N`` runs the suite on a busy machine: N CPU-bound processes (``while 1: pass``)
run from the start of the session to its end, and are killed by PID afterwards. With one per
core (``--cpu-hogs 2`` here) it shows that no test depends on the machine being quiet:

    python -m pytest -q --cpu-hogs 2
"""
from __future__ import annotations

import subprocess
import sys
from typing import Iterator

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--cpu-hogs", type=int, default=0, metavar="N",
                     help="run N CPU-bound processes for the whole session (a busy machine)")


@pytest.fixture(scope="session", autouse=True)
def cpu_hogs(request: pytest.FixtureRequest) -> Iterator[list[int]]:
    """The PIDs of the --cpu-hogs processes (none by default)."""
    n = int(request.config.getoption("--cpu-hogs"))
    if n < 0:
        raise pytest.UsageError(f"--cpu-hogs must be >= 0, got {n}")
    hogs = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n)]
    try:
        yield [h.pid for h in hogs]
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
