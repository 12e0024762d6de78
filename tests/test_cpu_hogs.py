"""The --cpu-hogs processes (tests/conftest.py) end by themselves once pytest is gone: a run stopped by SIGTERM
skips pytest_unconfigure, and session 9 found two hogs still spinning after one."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from conftest import HOG

PARENT = ("import subprocess, sys, time\n"
          "h = subprocess.Popen([sys.executable, '-c', sys.argv[1]])\n"
          "print(h.pid, flush=True)\n"
          "time.sleep(60)\n")


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return "gone"


def test_a_hog_ends_when_its_parent_is_killed() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT, HOG], stdout=subprocess.PIPE, text=True)
    hog = -1
    try:
        assert parent.stdout is not None
        hog = int(parent.stdout.readline())
        time.sleep(0.3)
        assert _state(hog) in ("R", "S"), _state(hog)            # spinning while pytest lives
        parent.send_signal(signal.SIGTERM)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _state(hog) not in ("gone", "Z") and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _state(hog) in ("gone", "Z")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=10)
        if hog > 0 and _state(hog) not in ("gone", "Z"):
            os.kill(hog, signal.SIGKILL)
