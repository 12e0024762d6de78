"""Robustness benchmark: the ground station against sitl-plant under noise, random disturbance, a
heavier vehicle and yaw (python scripts/bench_robustness.py --help).

Each scenario starts a real ``sitl-plant --clock lockstep`` and a real ``ilc-gcs fly`` process
talking MAVLink over UDP loopback, eq. 5.2 on unless the scenario says otherwise, and prints one
table: scenario, max position error per iteration (measured, and true where the plant publishes
its ground truth), aborts, saturated fraction, wall time; under a row, the issue-10 claim it is judged on
(noise, random disturbance, heavier vehicle, below 1 mm by iteration 5, heading), met or not.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from gcs_process import free_udp_port, gcs_command, start_plant, stop  # noqa: E402

EQ52 = ["--disturbance", "repetitive"]
NOISE = ["--noise-pos-m", "0.005", "--noise-att-rad", "0.0035"]          # 5 mm, 0.2 deg
NOISE_VEL = [*NOISE, "--noise-vel-m-s", "0.01"]
HEAVY = ["--param", "MDL_MASS_KG=0.676", "--param", "MDL_IXX=0.007474", "--param", "MDL_IYY=0.00747",
         "--param", "MDL_IZZ=0.013452"]


@dataclass(frozen=True)
class Scenario:
    """One row of the table: plant options, mission, iterations."""

    name: str
    plant_args: tuple[str, ...]
    mission: str
    iterations: int
    config: str = ""              # TOML for ilc-gcs fly --config ("" = defaults)
    claim: str = ""               # which of issue 10's claims the row is judged on (CLAIMS)


MISSIONS = ("takeoff", "landing", "xy", "xy_long", "circle")
HEADING = "[learner]\nheading_gain = 6.0\n"
SCENARIOS: tuple[Scenario, ...] = (
    *(Scenario(f"clean {m}", tuple(EQ52), m, 9, claim="below_1_mm_by_5") for m in MISSIONS),
    *(Scenario(f"noise {m}", (*EQ52, *NOISE), m, 50, claim="noise") for m in MISSIONS),
    *(Scenario(f"noise+velocity 1 cm/s {m}", (*EQ52, *NOISE_VEL), m, 50, claim="noise") for m in MISSIONS),
    *(Scenario(f"random dist. {m}", ("--disturbance", "random"), m, 30, claim="random") for m in MISSIONS),
    *(Scenario(f"mass +30% {m}", (*EQ52, *HEAVY), m, 15, claim="non_increasing") for m in MISSIONS),
    Scenario("mass +15% xy", (*EQ52, "--param", "MDL_MASS_KG=0.598"), "xy", 9, claim="below_1_mm_by_5"),
    Scenario("mass +30% half dist. xy", ("--disturbance", "repetitive", "--disturbance-level", "0.5", *HEAVY), "xy", 9,
             claim="below_1_mm_by_5"),
    Scenario("heading takeoff (heading_gain 6)", tuple(EQ52), "takeoff", 9, HEADING, claim="heading"),
    Scenario("heading landing (heading_gain 6)", tuple(EQ52), "landing", 9, HEADING, claim="heading"),
)


def run(s: Scenario, timeout_s: float) -> dict:
    """Fly one scenario; its report (iterations, rc) as a dict."""
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        extra: list[str] = []
        if s.config:
            (Path(tmp) / "gcs.toml").write_text(s.config)
            extra = ["--config", str(Path(tmp) / "gcs.toml")]
        plant = start_plant(port, ["--clock", "lockstep", *s.plant_args], max_wall_s=timeout_s + 30)
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(gcs_command(port, ["--mission", s.mission, "--iterations", str(s.iterations),
                                                     "--json", str(report), *extra]),
                                  capture_output=True, text=True, timeout=timeout_s)
        finally:
            stop(plant)
        wall = time.perf_counter() - t0
        data = json.loads(report.read_text()) if report.exists() else {"iterations": []}
    data["rc"], data["wall_s"], data["stdout"], data["stderr"] = proc.returncode, wall, proc.stdout, proc.stderr
    return data


def _fmt(values: list[float]) -> str:
    return " ".join(f"{v:.2g}" for v in values)


def noise_claim(true_m: list[float]) -> str:
    """Issue 10's noise claim over 50 iterations: the max true error over iterations 10-50 (below 5 mm) and the
    creep ratio, max of 41-50 over max of 11-20 (at most 1.25); "" for a shorter run."""
    if len(true_m) < 50:
        return ""
    worst = max(true_m[9:50])
    above = sum(1 for v in true_m[9:50] if v >= 5e-3)
    creep = max(true_m[40:50]) / max(true_m[10:20])
    return (f"max of it. 10-50 {worst * 1e3:.2f} mm ({above} of 41 at or above 5 mm), "
            f"max 41-50 / max 11-20 = {creep:.2f}: {'met' if worst < 5e-3 and creep <= 1.25 else 'NOT met'}")


def random_claim(true_m: list[float]) -> str:
    """Issue 10's random-disturbance claim: no iteration above 1.5 x iteration 1, the mean of 10-30 below it."""
    if len(true_m) < 30:
        return ""
    ratio, mean = max(true_m) / true_m[0], sum(true_m[9:30]) / 21 / true_m[0]
    met = "met" if ratio <= 1.5 and mean < 1.0 else "NOT met"
    return f"max / it. 1 = {ratio:.2f} (at most 1.5), mean of 10-30 / it. 1 = {mean:.2f} (below 1): {met}"


def non_increasing_claim(true_m: list[float]) -> str:
    """Issue 10's heavier-vehicle claim: the error non-increasing after iteration 3 (the largest rise, if any)."""
    rises = [(true_m[k + 1] / true_m[k] - 1.0, k + 2) for k in range(2, len(true_m) - 1) if true_m[k + 1] > true_m[k]]
    if not rises:
        return f"non-increasing after iteration 3 (to {len(true_m)}): met"
    rise, k = max(rises)
    return f"largest rise after iteration 3: {100 * rise:+.1f} % at iteration {k} ({len(rises)} rise(s)): NOT met"


def below_1_mm_by_5_claim(true_m: list[float]) -> str:
    """Below 1 mm by iteration 5 (the clean results, mass +15 %, half disturbance)."""
    if len(true_m) < 5:
        return ""
    return f"iteration 5 {true_m[4] * 1e3:.3f} mm: {'met' if true_m[4] < 1e-3 else 'NOT met'} (below 1 mm)"


def heading_claim(psi_deg: list[float]) -> str:
    """The heading claim: the max of |psi| below 0.5 deg by iteration 5."""
    if len(psi_deg) < 5:
        return ""
    return f"max psi at iteration 5 {psi_deg[4]:.2f} deg: {'met' if psi_deg[4] < 0.5 else 'NOT met'} (below 0.5 deg)"


def claim_line(s: Scenario, true_m: list[float], psi_deg: list[float]) -> str:
    """The row's claim, judged ("" where the scenario has none or the run is too short)."""
    if not true_m or s.claim == "":
        return ""
    if s.claim == "heading":
        return heading_claim(psi_deg)
    judge = {"noise": noise_claim, "random": random_claim, "non_increasing": non_increasing_claim,
             "below_1_mm_by_5": below_1_mm_by_5_claim}[s.claim]
    return judge(true_m)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--only", action="append", default=[], help="run only scenarios whose name contains this")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--timeout-s", type=float, default=900.0, help="per scenario (default: 900)")
    p.add_argument("--json", type=Path, help="write every scenario's figures here")
    args = p.parse_args(argv)
    rows = [s for s in SCENARIOS if not args.only or any(o in s.name for o in args.only)]
    if args.list:
        for s in rows:
            print(f"{s.name}: sitl-plant {' '.join(s.plant_args)}; --mission {s.mission} x {s.iterations}")
        return 0
    out = {}
    print("| scenario | max position error per iteration, m (measured) | true | aborts | saturated fraction "
          "| max psi, deg | wall s |")
    print("|---|---|---|---|---|---|---|")
    for s in rows:
        d = run(s, args.timeout_s)
        its = d["iterations"]
        meas = [max(it["e_x_m"], it["e_y_m"], it["e_z_m"]) for it in its]
        true = [it["true_max_position_error_m"] for it in its if it.get("true_max_position_error_m") is not None]
        sat = [it["saturated_fraction"] for it in its if it.get("saturated_fraction") is not None]
        aborts = sum(1 for it in its if it["aborted"])
        psi = [it["psi_deg"] for it in its]
        print(f"| {s.name} | {_fmt(meas)} | {_fmt(true) or '-'} | {aborts} (rc {d['rc']}) | "
              f"{_fmt(sat) or '-'} | {_fmt(psi)} | {d['wall_s']:.0f} |", flush=True)
        out[s.name] = {"measured_m": meas, "true_m": true, "saturated_fraction": sat, "aborts": aborts, "psi_deg": psi,
                       "rc": d["rc"], "wall_s": d["wall_s"]}
        if claim := claim_line(s, true, psi):
            print(f"|   {s.name}: {claim} | | | | | |", flush=True)
        if d["rc"] not in (0, 1):
            print(d["stderr"][-2000:], file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
