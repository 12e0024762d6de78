"""Benchmark the physical plant: raw RK4 steps/s and AttitudeControlledPlant.advance() calls/s.

Run: ``python scripts/bench_physics.py`` (``--help`` for options). Single-threaded; the first
call compiles (or loads the numba cache) and is not timed.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from sitl_plant.inner_loop import AttitudeControlledPlant, AttitudeSetpoint
from sitl_plant.params import OS4
from sitl_plant.physics import make_state, pack_params, simulate_open_loop


def _best_rate(fn, count: int, repeats: int) -> float:
    fn()  # warm-up / compile
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = max(best, count / (time.perf_counter() - t0))
    return best


def bench_physics_steps_per_s(n_steps: int = 200_000, repeats: int = 3) -> float:
    """Open-loop RK4 physics steps per second (17 states, held rotor commands), best of repeats."""
    hover = OS4.hover_omega_rad_s
    p = pack_params(OS4)
    cmd = np.array([hover * 1.001, hover, hover * 0.999, hover])
    table = np.zeros((n_steps, 3, 4))

    def run() -> None:
        x = make_state(pos_ned_m=(0.0, 0.0, -10.0), rotor_omega_rad_s=(hover,) * 4)
        simulate_open_loop(x, cmd, n_steps, 1e-3, p, table)

    return _best_rate(run, n_steps, repeats)


def bench_advance_calls_per_s(n_calls: int = 20_000, ticks_per_call: int = 10, repeats: int = 3) -> float:
    """AttitudeControlledPlant.advance(setpoint, ticks_per_call) calls per second, best of repeats."""
    plant = AttitudeControlledPlant()
    sp = AttitudeSetpoint(roll_rad=0.05, pitch_rad=-0.03, yaw_rad=0.1, thrust_n=plant.hover_thrust_n)

    def run() -> None:
        plant.reset(pos_ned_m=(0.0, 0.0, -10.0))
        for _ in range(n_calls):
            plant.advance(sp, ticks_per_call)

    return _best_rate(run, n_calls, repeats)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=200_000, help="open-loop RK4 steps per timing (default 200000)")
    ap.add_argument("--calls", type=int, default=20_000, help="advance() calls per timing (default 20000)")
    ap.add_argument("--ticks", type=int, default=10, help="physics ticks per advance() call (default 10)")
    ap.add_argument("--repeats", type=int, default=3, help="timings per figure, best is reported (default 3)")
    args = ap.parse_args(argv)
    if min(args.steps, args.calls, args.ticks, args.repeats) < 1:
        ap.error("--steps, --calls, --ticks and --repeats must be >= 1")
    steps = bench_physics_steps_per_s(args.steps, args.repeats)
    calls = bench_advance_calls_per_s(args.calls, args.ticks, args.repeats)
    print(f"physics RK4 steps/s (open loop):              {steps:12,.0f}")
    print(f"advance() calls/s ({args.ticks} ticks, attitude loop): {calls:12,.0f}"
          f"  = {calls * args.ticks:,.0f} controlled ticks/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
