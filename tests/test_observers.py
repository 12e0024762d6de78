"""The ground station's per-iteration observations (ilc_gcs.report.observers) from real MAVLink
messages, the summary's optional fields on the wire (old records still load), and the config keys
of the estimator and the learning gain."""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from ilc_gcs.config import (  # noqa: E402
    ConfigError,
    estimation_settings,
    heading_settings,
    iteration_settings,
    load_config,
    repeat_settings,
)
from ilc_gcs.estimation import RepeatSettings  # noqa: E402
from ilc_gcs.learning.heading import HeadingSettings  # noqa: E402
from ilc_gcs.report.observers import IterationObserver, NoteOnce, SaturationMonitor  # noqa: E402
from protocol.json_payloads import decode_summary, encode_summary  # noqa: E402
from protocol.mavlink_profile import GROUND_TRUTH_NAME  # noqa: E402
from protocol.summary import IterationSummary, summarize  # noqa: E402


def _truth(t_ms: int, ned: tuple[float, float, float]) -> object:
    return mavlink.MAVLink_debug_vect_message(GROUND_TRUTH_NAME.encode(), t_ms * 1000, *ned)


def test_true_error_is_taken_at_the_samples_stamps() -> None:
    desired = np.array([[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.2, 0.0, 2.0]])      # thesis frame, Z up
    obs = IterationObserver(desired, 10.0, print, rate_hz=100.0)      # ground truth at every sample
    obs.feed(_truth(990, (9.0, 9.0, -9.0)))             # before the iteration: ignored
    for i, north in enumerate((0.0, 0.1, 0.23)):
        obs.feed(_truth(1000 + 10 * i, (north, 0.0, -2.0)))
    s = obs.annotate(summarize(1, np.zeros((3, 3)), np.zeros((3, 3)), 0.02, 0.1), t0_ms=1000)
    assert s.true_max_position_error_m == pytest.approx(0.03)
    assert "true |e| 3.000e-02 m" in s.progress_line()
    missing = obs.annotate(summarize(2, np.zeros((3, 3)), np.zeros((3, 3)), 0.02, 0.1), t0_ms=5000)
    assert missing.true_max_position_error_m is None     # no ground truth: not claimed
    obs.feed(_truth(2000, (0.0, 0.0, -2.0)))
    obs.feed(_truth(2020, (0.25, 0.0, -2.0)))  # the 2010 datagram was lost: 1 of 2 < 90 % (sample 0 left out)
    assert obs.annotate(summarize(3, np.zeros((3, 3)), np.zeros((3, 3)), 0.02, 0.1), t0_ms=2000
                        ).true_max_position_error_m is None


def test_saturated_fraction_from_servo_outputs_and_actuator_status() -> None:
    mon = SaturationMonitor()
    for t, pwm in ((0, 1500), (10, 2000), (20, 1500), (30, 1500)):
        mon.feed(mavlink.MAVLink_servo_output_raw_message(t * 1000, 0, pwm, 1500, 1500, 1500, 0, 0, 0, 0))
    assert mon.fraction(0, 30) == pytest.approx(0.25)
    for t, out in ((0, 1.0), (10, 0.5)):
        mon.feed(mavlink.MAVLink_actuator_output_status_message(t * 1000, 4, [out, 0.5, 0.5, 0.5] + [0.0] * 28))
    assert mon.fraction(0, 10) == pytest.approx(0.5)     # normalized outputs win once they come
    assert mon.fraction(100, 200) is None


def test_infeasibility_is_said_once() -> None:
    said: list[str] = []
    obs = IterationObserver(np.zeros((2, 3)), 10.0, said.append)
    for k in range(1, 4):
        for t in (0, 10):
            obs.feed(mavlink.MAVLink_actuator_output_status_message((1000 * k + t) * 1000, 4, [1.0] * 32))
        obs.annotate(summarize(k, np.full((2, 3), 0.3), np.zeros((2, 3)), 0.01, 0.1), t0_ms=1000 * k)
    assert len(said) == 1 and "infeasible" in said[0] and "100 %" in said[0]


def test_infeasibility_is_said_when_iteration_1_aborts_saturated_and_only_then() -> None:
    said: list[str] = []
    obs = IterationObserver(np.zeros((2, 3)), 10.0, said.append)
    aborted = replace(summarize(2, np.full((2, 3), 0.3), np.zeros((2, 3)), 0.01, 0.1), aborted=True, note="bound")
    for t in (0, 10):
        obs.feed(mavlink.MAVLink_actuator_output_status_message((2000 + t) * 1000, 4, [1.0] * 32))
    obs.annotate(aborted, t0_ms=2000)                    # a later iteration's abort: learning may be to blame
    assert said == []
    for t in (0, 10):
        obs.feed(mavlink.MAVLink_actuator_output_status_message((1000 + t) * 1000, 4, [1.0] * 32))
    obs.annotate(replace(aborted, k=1), t0_ms=1000)
    obs.annotate(replace(aborted, k=1), t0_ms=1000)
    assert len(said) == 1 and "infeasible" in said[0] and "100 % of iteration 1" in said[0]


def test_infeasibility_is_said_for_a_completed_iteration_1_saturated_beyond_first_fraction() -> None:
    """A completed iteration 1 with the rotors saturated 50 % of it (above first_fraction, 25 %) is said
    to be infeasible; one at 10 % (velocity noise on a take-off) is not."""
    for share, expected in ((0.5, 1), (0.1, 0)):
        said: list[str] = []
        obs = IterationObserver(np.zeros((10, 3)), 10.0, said.append)
        saturated = round(share * 10)
        for j in range(10):
            out = [1.0 if j < saturated else 0.5] + [0.5] * 31
            obs.feed(mavlink.MAVLink_actuator_output_status_message((1000 + 10 * j) * 1000, 4, out))
        obs.annotate(summarize(1, np.full((10, 3), 0.3), np.zeros((10, 3)), 0.1, 0.1), t0_ms=1000)
        assert len(said) == expected, (share, said)
        if expected:
            assert f"{100 * share:.0f} % of iteration 1 on feedback alone" in said[0]


def test_summary_with_and_without_observations_round_trips() -> None:
    s = IterationSummary(3, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 5.0, 0.5, true_max_position_error_m=0.004,
                         saturated_fraction=0.25)
    assert decode_summary(encode_summary("q1", "xy", s))[2] == s
    plain = IterationSummary(3, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0, 5.0, 0.5)
    assert decode_summary(encode_summary("q1", "xy", plain))[2] == plain


def test_a_summary_written_before_the_observations_still_loads() -> None:
    import json

    from protocol.json_payloads import SUMMARY_SCHEMA, SUMMARY_UNITS, encode_json_payload
    body = {"k": 2, "e_x_m": 0.1, "e_y_m": 0.1, "e_z_m": 0.1, "phi_deg": 1.0, "theta_deg": 1.0, "psi_deg": 1.0,
            "sim_time_s": 5.0, "wall_time_s": 0.3, "aborted": False, "note": ""}
    _, _, old = decode_summary(encode_json_payload(SUMMARY_SCHEMA, {"vehicle_id": "q1", "mission": "xy",
                                                                    "summary": body}, SUMMARY_UNITS))
    assert old.true_max_position_error_m is None and old.saturated_fraction is None
    assert json.loads(json.dumps(old.to_dict()))["k"] == 2


def test_config_keys_of_estimation_and_learning_gain(tmp_path: Path) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text('[learner]\nlearning_gain = "auto"\nforgetting = 0.1\nheading_gain = 2.0\n'
                    'repeat_tolerance = 0.5\nnonrepeating_learning_gain = 0.25\n'
                    '[estimation]\nposition_noise_m = 0.005\nvelocity_noise_m_s = "auto"\n')
    cfg = load_config(path)
    est, it, hd = estimation_settings(cfg), iteration_settings(cfg), heading_settings(cfg)
    rp = repeat_settings(cfg)
    assert rp.tolerance == 0.5 and rp.learning_gain == 0.25 and rp.schedule_s_max == RepeatSettings().schedule_s_max
    assert est.position_noise_m == 0.005 and est.velocity_noise_m_s is None and est.kind == "kalman"
    assert it.learning_gain is None and it.forgetting == 0.1 and it.min_learning_gain == 0.1
    assert hd.gain == 2.0 and hd.lead_samples == HeadingSettings().lead_samples == 100


@pytest.mark.parametrize("text, needle", [
    ("[estimation]\nnoise = 1\n", "unknown key"),
    ("[estimation]\nposition_noise_m = -1\n", "number >= 0 or \"auto\""),
    ("[learner]\nlearning_gain = \"fast\"\n", "number >= 0 or \"auto\""),
])
def test_bad_estimation_keys_are_errors(tmp_path: Path, text: str, needle: str) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_config(path)


def test_a_note_is_printed_once() -> None:
    printed: list[str] = []
    watch = NoteOnce(printed.append)
    for note in (None, "the disturbance does not repeat", "the disturbance does not repeat", None):
        watch.check(note)
    assert printed == ["the disturbance does not repeat"]
