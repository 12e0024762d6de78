"""mavilc-inprocess: the per-iteration JSON records and clear errors, run as a user runs it."""
from __future__ import annotations

import json
import subprocess
import sys

from protocol.summary import SUMMARY_FIELDS


def _run(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ilc_gcs.runner.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_json_records_and_learning(tmp_path):
    out = tmp_path / "run.json"
    r = _run("--mission", "takeoff", "--law", "spd", "--iterations", "3", "--json", str(out), "--plots",
             str(tmp_path / "plots"))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["mission"] == "takeoff" and data["law"] == "spd"
    its = data["iterations"]
    assert [it["k"] for it in its] == [1, 2, 3]
    for it in its:
        assert set(SUMMARY_FIELDS) <= set(it)
    errs = [max(it["e_x_m"], it["e_y_m"], it["e_z_m"]) for it in its]
    assert errs[2] < errs[0] / 10
    assert errs[2] < 0.01
    assert (tmp_path / "plots" / "convergence.png").stat().st_size > 10_000
    assert r.stdout.count("iter ") == 3          # one progress line per iteration


def test_thesis_mode_matches_table_5_1_row_1(tmp_path):
    out = tmp_path / "t.json"
    r = _run("--model", "thesis", "--law", "pd", "--iterations", "1", "--json", str(out))
    assert r.returncode == 0, r.stderr
    it = json.loads(out.read_text())["iterations"][0]
    assert abs(it["psi_deg"] / 6.8584 - 1) < 0.02
    assert abs(it["e_x_m"] / 0.5423 - 1) < 0.10


def test_unknown_mission_is_a_clear_error():
    r = _run("--mission", "loop_the_loop")
    assert r.returncode == 2
    assert "unknown mission 'loop_the_loop'" in r.stderr and "takeoff" in r.stderr


def test_bad_trajectory_file_is_named(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0,0,nan\n")
    r = _run("--trajectory", str(bad))
    assert r.returncode == 2
    assert "bad.csv" in r.stderr
