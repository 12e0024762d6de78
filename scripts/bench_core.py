#!/usr/bin/env python3
"""Benchmark the learning core: thesis-exact runs, Table 5-1, physical plant steps, batch sweep.

    python scripts/bench_core.py [--configs 1000]

Prints wall times and rates; JIT compilation is warmed up first and not counted.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ilc_gcs.learning.schedules import make_schedule
from ilc_gcs.missions.thesis import get_mission
from sitl_plant.thesis_model import STANDARD_GAINS, ThesisExactConfig, ThesisExactRunner, batch_sweep
from sitl_plant.thesis_reference import GAIN_SETS

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_physics import bench_physics_steps_per_s  # noqa: E402  (sibling script)


def takeoff_9(schedule: str = "const") -> float:
    t0 = time.perf_counter()
    ThesisExactRunner(get_mission("takeoff"), make_schedule(schedule), ThesisExactConfig()).run(9)
    return time.perf_counter() - t0


def table_5_1() -> float:
    t0 = time.perf_counter()
    for gains in GAIN_SETS:
        ThesisExactRunner(get_mission("takeoff"), make_schedule("const"), ThesisExactConfig(k_pon=gains)).run(9)
    return time.perf_counter() - t0


def sweep(n_configs: int, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    sets = np.asarray(STANDARD_GAINS) * rng.uniform(0.5, 1.5, size=(n_configs, 6))
    t0 = time.perf_counter()
    batch_sweep(get_mission("takeoff"), sets, np.ones(9))
    wall = time.perf_counter() - t0
    return wall, n_configs / wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", type=int, default=1000, help="gain configurations in the batch sweep")
    args = ap.parse_args(argv)
    takeoff_9()
    sweep(2)                                                 # warm up the JIT
    print(f"thesis-exact take-off, 9 iterations, PD : {takeoff_9('const'):.3f} s wall")
    print(f"thesis-exact take-off, 9 iterations, SPD: {takeoff_9('k'):.3f} s wall")
    print(f"full Table 5-1 (5 gain sets x 9 iterations): {table_5_1():.3f} s wall")
    print(f"physical plant, 1 kHz RK4 steps: {bench_physics_steps_per_s():,.0f} steps/s")
    wall, rate = sweep(args.configs)
    print(f"batch sweep: {args.configs} configurations x 9 iterations in {wall:.1f} s = {rate:.1f} configurations/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
