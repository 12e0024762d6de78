"""The ground station sees how far behind the vehicle it is, whatever else the vehicle sends (docs/real_autopilots.md,
"A backlog it could not see"): over real UDP on 127.0.0.1, a vehicle that sends one message per datagram (as
ArduCopter SITL does), rotor outputs among them (read later, for the report), is 0.4 s ahead of the sample the
ground station steps; the stepper must measure that, so that the re-flight rule can fire. Before the fix its
drain stopped at the first datagram of rotor outputs and it measured 0 ms behind. About 5 s."""
from __future__ import annotations

import socket
import time

from plant_process import free_udp_port
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ilc_gcs.link import LinkOptions, VehicleLink
from ilc_gcs.vehicles.clocked import VehicleClockStepper

AHEAD_MS = 400


class _Vehicle:
    """A sender of single-message datagrams to the ground station's port, as system 1."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", port)
        sock, dest = self.sock, self.dest

        class _Out:
            def write(self, data: bytes) -> None:
                sock.sendto(data, dest)
        self.mav = mavlink.MAVLink(_Out(), srcSystem=1, srcComponent=1)

    def tick(self, t_ms: int) -> None:
        """One tick's telemetry, each message its own datagram; the rotor outputs alone in theirs."""
        self.mav.attitude_send(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.mav.local_position_ned_send(t_ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0)
        self.mav.servo_output_raw_send(t_ms * 1000, 0, *([1500] * 8))


def connected(autopilot: int) -> tuple[VehicleLink, _Vehicle]:
    """A ground station link on a free port, bound to a _Vehicle whose heartbeat names ``autopilot``."""
    port = free_udp_port()
    link = VehicleLink(LinkOptions(connect=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=10.0))
    vehicle = _Vehicle(port)
    vehicle.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, autopilot, 0, 0, 3)
    link.connect()
    return link, vehicle


def test_the_stepper_measures_a_backlog_behind_datagrams_read_later() -> None:
    link, vehicle = connected(mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
    try:
        assert link.read_later(frozenset({mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}))
        stepper = VehicleClockStepper(link, 100.0)
        vehicle.tick(0)
        link.wait_for_telemetry(2.0)
        stepper.anchor()
        assert stepper.anchor_ms == 0.0
        for t_ms in range(10, AHEAD_MS + 10, 10):      # the vehicle runs on while the ground station is busy
            vehicle.tick(t_ms)
        time.sleep(0.1)                                 # all of it in the socket, none read yet
        state = stepper.step(0.0, 0.0, 0.0, (0.0, 0.0, 0.0), 0.5)
        assert abs(state.t_s - 0.010) < 1e-6            # the sample stepped is the next one, from the backlog
        assert stepper.max_behind_ms >= AHEAD_MS - 20, stepper.max_behind_ms   # ... and it knows how far behind
    finally:
        vehicle.sock.close()
        link.close()
