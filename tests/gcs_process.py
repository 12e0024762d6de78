"""A plant process and an ``ilc-gcs fly`` process talking over UDP loopback on a free port (for tests).

The plant sends to the GCS (``--out udpout:127.0.0.1:PORT``) and the GCS listens
(``--connect udpin:127.0.0.1:PORT``), the way a PX4 SITL and a ground station meet on 14550.
Every wait is bounded and both processes are killed on exit.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from plant_process import free_udp_port


def start_plant(port: int, args: list[str], max_wall_s: float = 120.0,
                env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "sitl_plant", "--out", f"udpout:127.0.0.1:{port}", "--max-wall-s", str(max_wall_s),
           *args]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)


def gcs_command(port: int, args: list[str], memory: bool = False) -> list[str]:
    """``ilc-gcs fly`` on the port; without ``memory`` it keeps no Zenoh memory (--no-memory), so tests
    that are not about memory never write to the user's default store."""
    return [sys.executable, "-u", "-m", "ilc_gcs.cli", "fly", "--connect", f"udpin:127.0.0.1:{port}",
            *([] if memory else ["--no-memory"]), *args]


def stop(proc: subprocess.Popen[Any] | None) -> None:
    if proc is None:
        return
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()


class GcsRun:
    """Plant + GCS; ``run()`` waits for the GCS to finish and returns (rc, stdout, stderr)."""

    def __init__(self, plant_args: list[str] | None, gcs_args: list[str], timeout_s: float = 120.0) -> None:
        self.port = free_udp_port()
        self.plant_args = plant_args
        self.gcs_args = gcs_args
        self.timeout_s = timeout_s
        self.plant: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> "GcsRun":
        if self.plant_args is not None:
            self.plant = start_plant(self.port, self.plant_args)
        return self

    def __exit__(self, *exc: object) -> None:
        stop(self.plant)

    def run(self) -> tuple[int, str, str]:
        proc = subprocess.run(gcs_command(self.port, self.gcs_args), capture_output=True, text=True,
                              timeout=self.timeout_s)
        return proc.returncode, proc.stdout, proc.stderr


def read_report(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text())


def max_errors(report: dict[str, Any]) -> list[float]:
    """Max position error per iteration (m), in order."""
    return [max(it["e_x_m"], it["e_y_m"], it["e_z_m"]) for it in report["iterations"]]


def wait_for_line(proc: subprocess.Popen[str], needle: str, timeout_s: float) -> list[str]:
    """Read proc's stdout lines until one contains needle; bounded in time."""
    import selectors
    assert proc.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not sel.select(timeout=0.2):
            if proc.poll() is not None:
                break
            continue
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    raise TimeoutError(f"no line with {needle!r} within {timeout_s} s; got {lines[-5:]}")
