#!/usr/bin/env python3
"""Run a real autopilot SITL (ArduCopter or PX4 SIH) in a loopback-only network namespace, and
commands (the ground station) inside that namespace with it.

    python scripts/real_sitl.py ardupilot --speedup 5 -- ilc-gcs fly --vehicle ardupilot --mission takeoff
    python scripts/real_sitl.py px4 --speedup 4 -- ilc-gcs fly --connect udpin:127.0.0.1:14540 --vehicle px4

The binaries are found through environment variables (what ``.ci/run`` sets when ../shared/sitl
exists): ARDUCOPTER_BIN (the arducopter executable; copter.parm beside it, or ARDUCOPTER_DEFAULTS)
and PX4_SITL_DIR (the folder holding ``install``, ``bin/px4`` and ``etc/``).

Isolation (both SITLs bind 0.0.0.0): the SITL runs under ``unshare -n`` with only ``lo`` up; the
commands join that namespace with ``nsenter -t PID -n``. PX4 also gets a private /tmp (its lock
files and sockets, ``unshare -m`` + tmpfs) and its rootfs there; the ground station keeps the real
file system. Needs root (unshare, nsenter). The SITL is stopped by its PID (SIGTERM, then SIGKILL
after a 2 s grace: ArduCopter may ignore SIGTERM at high speedup).
"""
from __future__ import annotations

import argparse
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

VEHICLES = ("ardupilot", "px4")
ARDUCOPTER_HOME = "-35.363261,149.165230,584,353"
STOP_GRACE_S = 2.0


class SitlUnavailable(RuntimeError):
    """The binary for a vehicle is not configured or not usable here; the message says why."""


@dataclass(frozen=True)
class SitlBinaries:
    """Where the SITLs are, from the environment."""

    arducopter_bin: Path | None
    arducopter_defaults: Path | None
    px4_dir: Path | None

    @classmethod
    def from_env(cls) -> "SitlBinaries":
        ac = os.environ.get("ARDUCOPTER_BIN")
        px4 = os.environ.get("PX4_SITL_DIR")
        ac_path = Path(ac) if ac else None
        defaults = os.environ.get("ARDUCOPTER_DEFAULTS")
        d_path = Path(defaults) if defaults else (ac_path.parent / "copter.parm" if ac_path else None)
        return cls(ac_path, d_path, Path(px4) if px4 else None)

    def unavailable(self, vehicle: str) -> str | None:
        """None if ``vehicle`` can run here, else the reason (for a test skip)."""
        if os.geteuid() != 0:
            return "real SITLs run in a private network namespace: needs root (unshare -n)"
        for tool in ("unshare", "nsenter", "ip"):
            if not any((Path(d) / tool).exists() for d in os.environ.get("PATH", "").split(os.pathsep)):
                return f"{tool} not found on PATH"
        if vehicle == "ardupilot":
            if self.arducopter_bin is None:
                return "ARDUCOPTER_BIN is not set (the arducopter SITL executable; .ci/run sets it from ../shared/sitl)"
            if not os.access(self.arducopter_bin, os.X_OK):
                return f"ARDUCOPTER_BIN={self.arducopter_bin} is not an executable file"
            if self.arducopter_defaults is None or not self.arducopter_defaults.is_file():
                return f"no copter.parm at {self.arducopter_defaults} (set ARDUCOPTER_DEFAULTS)"
            return None
        if vehicle == "px4":
            if self.px4_dir is None:
                return "PX4_SITL_DIR is not set (the px4 SITL folder with install, bin/, etc/; .ci/run sets it)"
            if not (self.px4_dir / "install").is_file() or not (self.px4_dir / "bin" / "px4").is_file():
                return f"PX4_SITL_DIR={self.px4_dir} has no install script or bin/px4"
            return None
        return f"unknown vehicle {vehicle!r}"


def sitl_shell(vehicle: str, bins: SitlBinaries, speedup: float, workdir: Path) -> tuple[list[str], str]:
    """The unshare flags and the shell script that brings up lo and execs the SITL."""
    if vehicle == "ardupilot":
        assert bins.arducopter_bin is not None and bins.arducopter_defaults is not None
        cmd = [str(bins.arducopter_bin), "--model", "+", "--speedup", f"{speedup:g}",
               "--defaults", str(bins.arducopter_defaults), "-I0", "--home", ARDUCOPTER_HOME,
               "--serial0", "udpclient:127.0.0.1:14550", "--serial1", "none", "--serial2", "none"]
        script = f"ip link set lo up && cd {shlex.quote(str(workdir))} && rm -f eeprom.bin && exec {shlex.join(cmd)}"
        return ["-n"], script
    assert bins.px4_dir is not None
    env = f"PX4_SIM_MODEL=sihsim_quadx PX4_SIMULATOR=sihsim PX4_SIM_SPEED_FACTOR={speedup:g}"
    script = ("ip link set lo up && mount --make-rprivate / && mount -t tmpfs tmpfs /tmp && "
              f"{shlex.quote(str(bins.px4_dir / 'install'))} /tmp/px4 >/dev/null && cd /tmp/px4 && "
              f"exec env {env} bin/px4 -d etc")
    return ["-n", "-m"], script


class RealSitl:
    """One SITL process in its own loopback-only namespace; ``run`` executes commands beside it."""

    def __init__(self, vehicle: str, speedup: float = 1.0, workdir: Path | None = None,
                 bins: SitlBinaries | None = None) -> None:
        if vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {VEHICLES}, got {vehicle!r}")
        self.vehicle, self.speedup = vehicle, speedup
        self.bins = bins or SitlBinaries.from_env()
        reason = self.bins.unavailable(vehicle)
        if reason is not None:
            raise SitlUnavailable(reason)
        self._tmp = None if workdir is not None else tempfile.TemporaryDirectory(prefix=f"sitl-{vehicle}-")
        self.workdir = Path(workdir if workdir is not None else self._tmp.name)   # type: ignore[union-attr]
        self.log_path = self.workdir / f"{vehicle}.log"
        self.proc: subprocess.Popen[bytes] | None = None
        self.started_mono = 0.0

    def start(self) -> "RealSitl":
        flags, script = sitl_shell(self.vehicle, self.bins, self.speedup, self.workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(["unshare", *flags, "bash", "-c", script], stdout=log,
                                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        self.started_mono = time.monotonic()
        deadline = time.monotonic() + 10.0          # the namespace exists once lo is up in it
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise SitlUnavailable(f"{self.vehicle} SITL exited at start ({self.proc.returncode}): "
                                      f"{self.log_tail()}")
            if self._lo_up():
                return self
            time.sleep(0.05)
        raise SitlUnavailable(f"{self.vehicle} SITL namespace did not come up: {self.log_tail()}")

    def _lo_up(self) -> bool:
        assert self.proc is not None
        r = subprocess.run(["nsenter", "-t", str(self.proc.pid), "-n", "ip", "-o", "link", "show", "lo"],
                           capture_output=True, text=True, timeout=5)
        return r.returncode == 0 and "UP" in r.stdout.split(">", 1)[0]

    def log_tail(self, chars: int = 2000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-chars:]
        except OSError:
            return ""

    def command(self, argv: list[str]) -> list[str]:
        """``argv`` wrapped to run in the SITL's network namespace."""
        if self.proc is None or self.proc.poll() is not None:
            raise RuntimeError(f"{self.vehicle} SITL is not running: {self.log_tail()}")
        return ["nsenter", "-t", str(self.proc.pid), "-n", "--", *argv]

    def run(self, argv: list[str], timeout_s: float, **kwargs: object) -> subprocess.CompletedProcess[str]:
        """Run ``argv`` beside the SITL (bounded by timeout_s); its output captured as text."""
        return subprocess.run(self.command(argv), capture_output=True, text=True, timeout=timeout_s, **kwargs)  # type: ignore[call-overload]

    def stop(self) -> None:
        proc = self.proc
        if proc is None:
            return
        if proc.poll() is None:
            try:
                os.killpg(proc.pid, signal.SIGTERM)
                proc.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(5.0)
            except ProcessLookupError:
                pass
        self.proc = None

    def __enter__(self) -> "RealSitl":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
        if self._tmp is not None:
            self._tmp.cleanup()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("vehicle", choices=VEHICLES)
    p.add_argument("--speedup", type=float, default=1.0, help="ArduCopter --speedup / PX4_SIM_SPEED_FACTOR (default 1)")
    p.add_argument("--workdir", type=Path, help="scratch directory for the SITL (default: a temporary one)")
    p.add_argument("--timeout-s", type=float, default=1800.0, help="bound on the command's run time (default 1800 s)")
    p.epilog = "then -- and the command to run beside the SITL"
    argv = list(sys.argv[1:] if argv is None else argv)
    cut = argv.index("--") if "--" in argv else len(argv)
    args, cmd = p.parse_args(argv[:cut]), argv[cut + 1:]
    if not cmd:
        p.error("give a command after --, e.g. -- ilc-gcs fly --vehicle ardupilot")
    try:
        with RealSitl(args.vehicle, args.speedup, args.workdir) as sitl:
            print(f"{args.vehicle} SITL pid {sitl.proc.pid if sitl.proc else '?'}, log {sitl.log_path}", flush=True)
            return subprocess.run(sitl.command(cmd), timeout=args.timeout_s).returncode
    except SitlUnavailable as exc:
        print(f"real_sitl: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
