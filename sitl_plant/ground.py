"""Ground contact: NED z = 0 is the ground; the vehicle rests on it, never goes below it."""
from __future__ import annotations

from sitl_plant.inner_loop import AttitudeControlledPlant

GROUND_EPS_M = 1e-3


def on_the_ground(down_m: float) -> bool:
    """At (or within GROUND_EPS_M above) the ground."""
    return down_m >= -GROUND_EPS_M


class GroundContact:
    """Whether the vehicle is on the ground, since when, and its contact with it."""

    def __init__(self) -> None:
        self.on_ground = True
        self.since_us = 0
        self._at_rest = False

    def place(self, down_m: float) -> None:
        """The vehicle was put at this height (a reset)."""
        self.on_ground = on_the_ground(down_m)

    def touched_down_at(self, t_us: int) -> None:
        """Count time on the ground from t_us (armed, reset)."""
        self.since_us = t_us

    def on_ground_s(self, t_us: int) -> float:
        """Seconds on the ground at t_us."""
        return (t_us - self.since_us) * 1e-6

    def update(self, plant: AttitudeControlledPlant, t_us: int, armed: bool, motors_on: bool) -> None:
        """After a step: land on the ground (level, at z = 0) when the vehicle reaches it going down or
        rests on it with the motors off; a disarmed vehicle on the ground comes to rest once."""
        pos = plant.pos_ned_m
        was = self.on_ground
        if on_the_ground(pos[2]) and (pos[2] > 0 or plant.vel_ned_m_s[2] >= 0 or not motors_on):
            if pos[2] > 0 or not was:
                self._settle(plant, pos[0], pos[1])
            if not was:
                self.since_us = t_us
            self.on_ground = True
        else:
            self.on_ground = False
        if self.on_ground and not armed and not self._at_rest:   # disarmed on the ground: at rest
            self._settle(plant, pos[0], pos[1])
            self._at_rest = True
        if armed:
            self._at_rest = False

    @staticmethod
    def _settle(plant: AttitudeControlledPlant, north_m: float, east_m: float) -> None:
        """On the ground here: level, yaw kept, at rest."""
        plant.reset(pos_ned_m=(north_m, east_m, 0.0), euler_rad=(0.0, 0.0, float(plant.euler_rad[2])), t_s=plant.t_s)
