#!/usr/bin/env python3
"""Reproduce the thesis's chapter 5 (thesis-exact mode) and sec. 4.3: Table 5-1, PD vs SPD, MIMO.

    python scripts/reproduce_thesis.py --out out/thesis --json out/thesis.json

Writes a markdown report (REPORT.md) and PNGs in --out, and the same figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ilc_gcs.benchmarks.mimo import mimo_report
from ilc_gcs.learning.schedules import make_schedule
from ilc_gcs.missions.thesis import MISSION_NAMES, get_mission
from ilc_gcs.report.plots import plot_convergence, plot_rotors, plot_tracking
from ilc_gcs.report.table import ReferenceRow, format_comparison, ratios
from ilc_gcs.report.trace import IterationTrace
from sitl_plant.thesis_model import StiffnessBudgetError, ThesisExactConfig, ThesisExactRunner
from sitl_plant.thesis_reference import COLUMNS, GAIN_SETS, SUSPECT_GAIN_SET, TABLE_5_1, TABLE_ITERATIONS


def _trace(it, label: str) -> IterationTrace:
    return IterationTrace(k=it.summary.k, t_s=it.t_s, pos_m=it.x[:, 0:3], pos_d_m=it.desired_pos_m,
                          angles_rad=it.x[:, 3:6], rotor_omega_rad_s=it.omega_rad_s, label=label)


def table_5_1(out: Path, lines: list[str]) -> list[dict]:
    rows: list[dict] = []
    lines.append("## Table 5-1: take-off, PD online ILC, thesis-exact\n")
    for gains in GAIN_SETS:
        runner = ThesisExactRunner(get_mission("takeoff"), make_schedule("const"), ThesisExactConfig(k_pon=gains))
        summaries = [it.summary for it in runner.run(max(TABLE_ITERATIONS))]
        ref = [ReferenceRow.from_values(k, TABLE_5_1[gains][k]) for k in TABLE_ITERATIONS]
        name = "[" + " ".join(f"{g:g}" for g in gains) + "]"
        suspect = (" (suspect in the thesis itself, see ERRATA; reported, not tuned to)"
                   if gains == SUSPECT_GAIN_SET else "")
        print(format_comparison(summaries, ref, title=f"gains {name}{suspect}"))
        lines.append(format_comparison(summaries, ref, title=f"gains {name}{suspect}", markdown=True) + "\n")
        rat = ratios(summaries, ref)
        for k in TABLE_ITERATIONS:
            s = summaries[k - 1]
            rows.append({"gains": list(gains), "k": k, **{c: getattr(s, c) for c in COLUMNS},
                         "thesis": dict(zip(COLUMNS, TABLE_5_1[gains][k], strict=True)), "ratio": rat[k],
                         "suspect": bool(suspect)})
    return rows


def convergence(out: Path, lines: list[str], iterations: int) -> dict:
    lines.append("## PD against SPD, all missions (thesis-exact, eq. 5.2 disturbance)\n")
    result: dict = {}
    for mission in MISSION_NAMES:
        series = {}
        result[mission] = {}
        for label, sched in (("PD online", "const"), ("SPD s(k)=k", "k")):
            runner = ThesisExactRunner(get_mission(mission), make_schedule(sched), ThesisExactConfig())
            its = []
            try:
                for _ in range(iterations):
                    its.append(runner.run_iteration())
            except StiffnessBudgetError as exc:
                print(f"  {mission} {label}: stopped: {exc}")
            series[label] = [it.summary for it in its]
            result[mission][label] = [it.summary.to_dict() for it in its]
            if mission == "takeoff":
                picks = [its[i] for i in (0, 2, 5) if i < len(its)]
                plot_tracking([_trace(it, f"{label} k={it.summary.k}") for it in picks],
                              out / f"tracking_{mission}_{sched}.png", title=f"Take-off, {label} (cf. Figs. 5-6, 5-7)")
                plot_rotors(_trace(its[-1], f"{label} k={its[-1].summary.k}"), out / f"rotors_{mission}_{sched}.png",
                            title=f"Rotor speeds (listing's sqrt(inv(C) u), ERRATA item 5), {label}")
        plot_convergence(series, out / f"convergence_{mission}.png", title=f"{mission}: PD vs SPD (cf. Fig. 5-5)")
        first = {lab: next((s.k for s in ss if s.max_position_error_m < 0.01), None) for lab, ss in series.items()}
        lines.append(f"- **{mission}**: first iteration below 1 cm: PD {first['PD online']}, SPD {first['SPD s(k)=k']};"
                     f" final max error PD {series['PD online'][-1].max_position_error_m:.3e} m,"
                     f" SPD {series['SPD s(k)=k'][-1].max_position_error_m:.3e} m  ![](convergence_{mission}.png)")
        print(f"{mission:15s} first < 1 cm: {first}")
    lines.append("")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("out/thesis"), help="directory for REPORT.md and PNGs")
    ap.add_argument("--json", type=Path, default=None, help="write all figures as JSON here")
    ap.add_argument("--iterations", type=int, default=9, help="iterations for the PD vs SPD comparison")
    ap.add_argument("--skip-mimo", action="store_true", help="skip the sec. 4.3 MIMO benchmark")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    lines = ["# mavilc: reproduction of the thesis (thesis-exact mode)\n",
             "Model: eq. 4.75 as the listing runs it, with a11 = l/Ix (ERRATA item 1), continuous feedback inside"
             " a fixed-step RK4, the listing's one-sample look-ahead hold, eq. 5.2 disturbance.\n"]
    data: dict = {"table_5_1": table_5_1(args.out, lines)}
    data["convergence"] = convergence(args.out, lines, args.iterations)
    if not args.skip_mimo:
        lines.append("## Sec. 4.3 MIMO benchmark (qualitative)\n")
        mimo = mimo_report(args.out)
        data["mimo"] = mimo
        for name, ok in mimo.get("checks", {}).items():
            lines.append(f"- {name}: {'holds' if ok else 'does NOT hold'}")
        lines.append("\n![](mimo_fig4_3_p_vs_d_online.png) ![](mimo_fig4_4_pd_family.png)\n")
    data["wall_time_s"] = time.perf_counter() - t0
    (args.out / "REPORT.md").write_text("\n".join(lines) + "\n")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(data, indent=1, default=float))
    print(f"report: {args.out / 'REPORT.md'}  ({data['wall_time_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
