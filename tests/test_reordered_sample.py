"""A vehicle that stamps on the ground station's grid (our plant) and a link that delivers a later datagram first
(a relay with jitter): the stepper waits for the sample's own stamp instead of taking its neighbour, which is one
period off (a take-off at 3.75 m/s read one sample 37.5 mm off through 20 +- 5 ms, session 7). Over real UDP on
127.0.0.1, single-message datagrams; the position north is the stamp in metres, so the sample taken shows."""
from __future__ import annotations

import threading

from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_backlog_seen import _Vehicle, connected

from ilc_gcs.vehicles.clocked import GRID_STREAK, VehicleClockStepper


def _send(vehicle: _Vehicle, t_ms: int) -> None:
    vehicle.mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    vehicle.mav.local_position_ned_send(t_ms, t_ms * 1e-3, 0.0, -2.0, 0.0, 0.0, 0.0)


def _step(stepper: VehicleClockStepper) -> float:
    return stepper.step(0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0.5).north_m


def test_a_sample_delivered_after_its_neighbour_is_waited_for_on_a_grid_stamped_vehicle() -> None:
    link, vehicle = connected(mavlink.MAV_AUTOPILOT_PX4)
    try:
        stepper = VehicleClockStepper(link, 100.0, reorder_wait_s=2.0)     # generous: no race on a busy machine
        _send(vehicle, 0)
        link.wait_for_telemetry(2.0)
        stepper.anchor()
        t = 0
        for _ in range(GRID_STREAK):                   # on the grid: each sample at its own stamp
            t += 10
            _send(vehicle, t)
            assert abs(_step(stepper) - t * 1e-3) < 1e-6
        # the next sample's datagrams come after the one after it
        _send(vehicle, t + 20)
        late = threading.Timer(0.05, _send, (vehicle, t + 10))
        late.start()
        assert abs(_step(stepper) - (t + 10) * 1e-3) < 1e-6, "took the neighbour, one period off"
        late.join()
        assert abs(_step(stepper) - (t + 20) * 1e-3) < 1e-6 and stepper.neighbour_steps == 0
        # a sample that never comes: after the wait, its neighbour, counted
        stepper.reorder_wait_s = 0.05
        t += 20
        _send(vehicle, t + 20)
        assert abs(_step(stepper) - (t + 20) * 1e-3) < 1e-6 and stepper.neighbour_steps == 1
    finally:
        vehicle.sock.close()
        link.close()


def test_a_vehicle_whose_stamps_slip_a_millisecond_is_not_waited_for() -> None:
    """ArduCopter's stamps step 10 ms and now and then 11: after a streak on the grid the sample comes 1 ms late
    for good. That is no reordered datagram: the stepper takes it at once (no wait, nothing counted), where it
    waited reorder_wait_s before (20 ms of wall time a slip, 100 ms of vehicle time at x5)."""
    link, vehicle = connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    try:
        stepper = VehicleClockStepper(link, 100.0, reorder_wait_s=30.0)    # a wait would stop the test (timeout)
        _send(vehicle, 0)
        link.wait_for_telemetry(2.0)
        stepper.anchor()
        t = 0
        for _ in range(GRID_STREAK):
            t += 10
            _send(vehicle, t)
            assert abs(_step(stepper) - t * 1e-3) < 1e-6
        for _ in range(5):                             # slipped by 1 ms: each sample 1 ms after its stamp
            t += 10
            _send(vehicle, t + 1)
            assert abs(_step(stepper) - (t + 1) * 1e-3) < 1e-6
        assert stepper.neighbour_steps == 0 and stepper.late_steps == 0
    finally:
        vehicle.sock.close()
        link.close()
