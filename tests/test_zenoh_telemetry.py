"""Plant telemetry publisher: rate-limited newest-sample publishing; bad samples never reach the plant."""
from __future__ import annotations

import io
import math
import threading
import time

from test_zenoh_session import client_options

from ilc_gcs.memory.watch import watch
from protocol.records import encode_summary
from protocol.summary import IterationSummary
from protocol.telemetry import decode_telemetry
from protocol.zenoh_config import open_session
from protocol.zenoh_keys import summary_key, telemetry_key
from sitl_plant.telemetry_zenoh import TelemetryPublisher


def test_publishes_newest_sample_at_the_configured_rate() -> None:
    with open_session() as a, open_session(client_options(*a.listen)) as b:
        got = []
        sub = b.session.declare_subscriber(telemetry_key("quad3"),
                                           lambda s: got.append(decode_telemetry(s.payload.to_bytes())))
        with TelemetryPublisher(a.session, "quad3", rate_hz=20.0) as pub:
            t0 = time.monotonic()
            offers = 0
            while time.monotonic() - t0 < 1.0:
                t = time.monotonic() - t0
                pub.offer(t, (t, 0, -1), (1, 0, 0), (0, 0, 0), (200, 200, 200, 200), {"north_m": t})
                offers += 1
                time.sleep(0.0005)
            elapsed = time.monotonic() - t0
        time.sleep(0.2)
        sub.undeclare()
    assert offers > 200
    assert 0.5 * 20 * elapsed <= len(got) <= 20 * elapsed + 3      # ~20 Hz, not one per offer
    seqs = [s.seq for s in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(abs(s.setpoint["north_m"] - s.position_ned_m[0]) < 1e-12 for s in got)
    assert max(s.t_s for s in got) > 0.8                           # the newest samples, not a backlog


def test_bad_sample_is_dropped_and_publishing_goes_on() -> None:
    with open_session() as a:
        got = []
        sub = a.session.declare_subscriber(telemetry_key("quad3"),
                                           lambda s: got.append(decode_telemetry(s.payload.to_bytes())))
        with TelemetryPublisher(a.session, "quad3", rate_hz=50.0) as pub:
            pub.offer(0.0, (0, 0, math.nan), (0, 0, 0), (0, 0, 0), (1, 1, 1, 1))      # returns at once
            deadline = time.monotonic() + 3
            while pub.errors == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            pub.offer(1.0, (0, 0, -1), (0, 0, 0), (0, 0, 0), (1, 1, 1, 1))
            while not got and time.monotonic() < deadline:
                time.sleep(0.01)
        sub.undeclare()
    assert pub.errors == 1 and "non-finite" in pub.last_error
    assert [s.t_s for s in got] == [1.0]


def test_watch_prints_lines_and_warns_on_bad_payloads() -> None:
    with open_session() as a, open_session(client_options(*a.listen)) as b:
        out, err = io.StringIO(), io.StringIO()
        result = {}
        th = threading.Thread(target=lambda: result.setdefault("n", watch(b.session, "quad3", duration_s=10.0,
                                                                         count=2, out=out, err=err)))
        th.start()
        s = IterationSummary(5, 0.01, 0.02, 0.03, 1, 2, 3, 10, 0.2)
        deadline = time.monotonic() + 8
        while th.is_alive() and time.monotonic() < deadline:
            a.session.put(telemetry_key("quad3"), b"not json")
            a.session.put(summary_key("quad3", "square"), encode_summary("quad3", "square", s))
            time.sleep(0.1)
        th.join(timeout=5)
    assert result["n"] == 2
    lines = out.getvalue().splitlines()
    assert lines == [s.progress_line("summary quad3/square")] * 2
    assert "ignoring bad payload on mavilc/quad3/telemetry/state" in err.getvalue()


def test_plant_setpoint_names_are_published_with_their_units() -> None:
    """The names sitl_plant.zenoh_link.PlantTelemetry offers, thrust_norm included, pass validation."""
    import json
    plant_setpoint = {"roll_rad": 0.01, "pitch_rad": -0.02, "yaw_rad": 0.3, "thrust_norm": 0.55}
    with open_session() as a:
        raw: list[bytes] = []
        sub = a.session.declare_subscriber(telemetry_key("quad4"), lambda s: raw.append(s.payload.to_bytes()))
        with TelemetryPublisher(a.session, "quad4", rate_hz=50.0) as pub:
            deadline = time.monotonic() + 5
            while not raw and time.monotonic() < deadline:
                pub.offer(0.5, (0, 0, -1), (0, 0, 0), (0, 0, 0), (1, 1, 1, 1), plant_setpoint)
                time.sleep(0.01)
            pub.offer(0.6, (0, 0, -1), (0, 0, 0), (0, 0, 0), (1, 1, 1, 1), {"thrust": 0.5})   # no unit: dropped
            while pub.errors == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
        sub.undeclare()
    assert raw and pub.errors == 1 and "'thrust' has no known unit" in pub.last_error
    sample = decode_telemetry(raw[0])
    assert sample.setpoint == plant_setpoint
    units = json.loads(raw[0])["units"]
    assert units["setpoint.thrust_norm"] == "1" and units["setpoint.yaw_rad"] == "rad" and units["t_s"] == "s"
