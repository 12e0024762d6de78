"""``mavilc-inprocess``: fly mission x law x iterations with the plant in this process (no network).

    mavilc-inprocess --mission takeoff --law spd --iterations 9 --plots out/inproc --json out/inproc.json
    mavilc-inprocess --model thesis --mission takeoff --law pd --iterations 9
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from protocol.summary import IterationSummary, RunReport

from ..missions.files import TrajectoryFileError, load_trajectory
from ..missions.thesis import MISSION_NAMES, UnknownMissionError, get_mission
from ..report.plots import plot_convergence, plot_rotors, plot_tracking
from ..report.table import format_table
from ..report.trace import IterationTrace


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mavilc-inprocess", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="takeoff", help=f"built-in mission ({', '.join(MISSION_NAMES)})")
    ap.add_argument("--trajectory", type=Path, help="a user trajectory file (.csv or .toml) instead of --mission")
    ap.add_argument("--law", default="spd", choices=("pd", "spd"), help="PD online ILC or switching-gain SPD")
    ap.add_argument("--schedule", default=None, help="SPD schedule: k, k!, bounded (default: bounded on the"
                    " physical plant, k in thesis mode)")
    ap.add_argument("--iterations", type=int, default=9)
    ap.add_argument("--model", default="physical", choices=("physical", "thesis"),
                    help="physical plant over a sampled 100 Hz outer loop, or the thesis-exact model")
    ap.add_argument("--disturbance", default="repetitive", choices=("none", "repetitive", "random"))
    ap.add_argument("--json", type=Path, help="write the per-iteration summaries here")
    ap.add_argument("--plots", type=Path, help="write convergence, tracking and rotor PNGs in this directory")
    return ap


def _thesis(traj, args) -> tuple[list[IterationSummary], list[IterationTrace], dict]:
    from sitl_plant.thesis_model import StiffnessBudgetError, ThesisExactConfig, ThesisExactRunner

    from ..learning.schedules import make_schedule

    if args.disturbance == "random":
        raise ValueError("the thesis-exact model supports --disturbance none or repetitive")
    sched = "const" if args.law == "pd" else (args.schedule or "k")
    cfg = ThesisExactConfig(disturbance=args.disturbance)
    runner = ThesisExactRunner(traj, make_schedule(sched), cfg)
    summaries, traces = [], []
    for _ in range(args.iterations):
        try:
            it = runner.run_iteration()
        except StiffnessBudgetError as exc:
            print(f"stopped: {exc}")
            break
        print(it.summary.progress_line(), flush=True)
        summaries.append(it.summary)
        traces.append(IterationTrace(it.summary.k, it.t_s, it.x[:, 0:3], it.desired_pos_m, it.x[:, 3:6],
                                     it.omega_rad_s, label=f"k={it.summary.k}"))
    kp, kd = cfg.base_gains()
    return summaries, traces, {"kp": kp.tolist(), "kd": kd.tolist(), "schedule": [sched]}


def _physical(traj, args) -> tuple[list[IterationSummary], list[IterationTrace], dict]:
    from ..learning.quad_learner import LearnerConfig, QuadLearner
    from .inprocess import InProcessRunner, PlantSetup

    law = "pd_on" if args.law == "pd" else "spd"
    cfg = LearnerConfig(law=law, schedule=args.schedule or "bounded")
    learner = QuadLearner(traj, cfg)
    runner = InProcessRunner(learner, traj.initial_pos_m, PlantSetup(disturbance=args.disturbance),
                             control_rate_hz=cfg.control_rate_hz)
    summaries, traces = [], []
    for _ in range(args.iterations):
        it = runner.run_iteration()
        o = it.outcome
        print(o.summary.progress_line(), flush=True)
        summaries.append(o.summary)
        traces.append(IterationTrace(o.summary.k, o.t_s, o.pos_m, o.pos_d_m, o.angles_rad, it.rotor_omega_rad_s,
                                     label=f"k={o.summary.k}"))
    return summaries, traces, {"kp_xyz": list(cfg.gains.kp_xyz), "kd_xyz": list(cfg.gains.kd_xyz)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of mavilc-inprocess; returns the exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.iterations < 1:
            raise ValueError(f"--iterations must be >= 1, got {args.iterations}")
        traj = load_trajectory(args.trajectory) if args.trajectory else get_mission(args.mission)
        fly = _thesis if args.model == "thesis" else _physical
        summaries, traces, gains = fly(traj, args)
    except (UnknownMissionError, TrajectoryFileError, ValueError) as exc:
        print(f"mavilc-inprocess: error: {exc}", file=sys.stderr)
        return 2
    print(format_table(summaries, title=f"{traj.name}, {args.law.upper()}, {args.model} model"))
    if args.json:
        RunReport(traj.name, args.law, gains, summaries, extra={"model": args.model}).write_json(args.json)
        print(f"json: {args.json}")
    if args.plots and traces:
        args.plots.mkdir(parents=True, exist_ok=True)
        plot_convergence({args.law.upper(): summaries}, args.plots / "convergence.png", title=f"{traj.name}")
        picks = [traces[i] for i in sorted({0, min(2, len(traces) - 1), len(traces) - 1})]
        plot_tracking(picks, args.plots / "tracking.png", title=f"{traj.name}, {args.law.upper()}")
        plot_rotors(traces[-1], args.plots / "rotors.png")
        print(f"plots: {args.plots}/convergence.png, tracking.png, rotors.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
