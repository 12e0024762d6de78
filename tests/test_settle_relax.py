"""The settle that the vehicle's wander keeps from passing, and how PX4 flies back ([settle] relax_*, fly_back).

Real processes in real time: sitl-plant with the px4 (or ardupilot) personality, whose reported position
wanders in the air (``--position-wander-m``, sitl_plant/wander.py), and ilc-gcs flying a 2 s hop. PX4 SIH's
hover held a 4.77 cm/s window against a 4.71 cm/s criterion for 60 s and ended the run (session 12): after
relax_after_share of the timeout the settle passes within relax_factor x the criterion, once half the time left
has gone too within its square (two CPU hogs held one just beyond 2 x, session 14), and says so.
"""
from __future__ import annotations

from pathlib import Path

import pytest
from gcs_process import GcsRun, read_report

pytestmark = pytest.mark.timeout(150)
HOP_TOML = 'name = "hop"\n[[segment]]\nduration_s = 2.0\nfrom = [0.0, 0.0, 0.0]\nto = [0.0, 0.0, 1.0]\n'
WANDER = ["--position-wander-m", "0.01,0.01,0.01"]        # 1 cm sd, tau 1 s: far beyond the criterion below
# fixed tolerances (no rest measurement) a wandering estimate never meets: 0.2 mm, 0.5 mm/s
TIGHT = "[settle]\nrest_s = 0\nposition_tol_m = 0.0002\nspeed_tol_m_s = 0.0005\ntimeout_s = 6\n"


def _hop(tmp_path: Path, autopilot: str, settle_toml: str, iterations: int = 2) -> tuple[int, str, str, Path]:
    mission, cfg, report = tmp_path / "hop.toml", tmp_path / "gcs.toml", tmp_path / "run.json"
    mission.write_text(HOP_TOML)
    cfg.write_text(settle_toml)
    args = ["--vehicle", autopilot, "--mission", str(mission), "--iterations", str(iterations),
            "--config", str(cfg), "--json", str(report)]
    with GcsRun(["--autopilot", autopilot, "--disturbance", "none", *WANDER], args, timeout_s=130.0) as run:
        rc, out, err = run.run()
    return rc, out, err, report


def test_a_settle_the_wander_keeps_from_passing_passes_relaxed_and_says_so(tmp_path: Path) -> None:
    rc, out, err, report = _hop(tmp_path, "px4", TIGHT + "relax_after_share = 0.5\nrelax_factor = 100\n")
    assert rc == 0, f"{out}\n{err}"
    assert "settled within 100 x the criterion (not met in its first 3 s" in out
    its = read_report(report)["iterations"]
    assert len(its) == 2 and not any(it["aborted"] for it in its)


def test_a_settle_still_not_passed_relaxes_once_more_and_says_how_far(tmp_path: Path) -> None:
    """10 x (2 mm, 5 mm/s) after 6 s does not hold a 1 cm wander; 100 x after 9 s (half the time left) does."""
    settle = TIGHT.replace("timeout_s = 6", "timeout_s = 12") + "relax_after_share = 0.5\nrelax_factor = 10\n"
    rc, out, err, report = _hop(tmp_path, "px4", settle, 1)
    assert rc == 0, f"{out}\n{err}"
    assert "settled within 100 x the criterion (not met in its first 9 s" in out
    assert "settled within 10 x" not in out
    its = read_report(report)["iterations"]
    assert len(its) == 1 and not its[0]["aborted"]


def test_without_relaxing_the_same_settle_ends_the_run_naming_the_failing_test(tmp_path: Path) -> None:
    rc, out, err, report = _hop(tmp_path, "px4", TIGHT + "relax_factor = 1\n")
    assert rc == 1, f"{out}\n{err}"
    r = read_report(report)
    assert "did not settle at the initial state" in r["reason"] and "within 6 s" in r["reason"]
    assert "best window:" in r["reason"] and "settled within" not in out
    assert r["iterations"] == [] and r["exit_status"] == 1          # the first settle, before iteration 1


def test_px4_flies_back_on_our_cascade_by_default_and_arducopter_refuses_position_targets(tmp_path: Path) -> None:
    """The fly-back is printed with its setting; ArduCopter in GUIDED_NOGPS takes attitude targets only, so a
    config asking it to fly back on position targets is refused (exit 2) before anything is armed."""
    rc, out, err, _ = _hop(tmp_path, "px4", "[settle]\nrest_s = 0\nposition_tol_m = 0.05\nspeed_tol_m_s = 0.1\n", 1)
    assert rc == 0, f"{out}\n{err}"
    assert "fly-back: attitude and thrust setpoints (our position hold) ([settle] fly_back = 'cascade')" in out
    rc, out, err, report = _hop(tmp_path, "ardupilot", '[settle]\nfly_back = "position_targets"\n', 1)
    assert rc == 2, f"{out}\n{err}"
    assert "[settle] fly_back must be one of 'cascade' for ardupilot, got 'position_targets'" in err
    assert "iter   1" not in out and read_report(report)["exit_status"] == 2
