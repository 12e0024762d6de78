"""Zenoh key expressions of mavilc: telemetry, iteration memory and summaries.

Every key starts with ``mavilc/<vehicle>``. Vehicle ids and mission names are single key chunks
of ``[A-Za-z0-9][A-Za-z0-9_-]*`` (at most 64 characters): no ``/``, no wildcard, no leading dot,
so a key maps one-to-one to a safe relative file path.

    mavilc/<vehicle>/telemetry/<stream>                 plant state (JSON), stream "state"
    mavilc/<vehicle>/ilc/<mission>/iter/<k>             outer (position) loop IterationRecord
    mavilc/<vehicle>/ilc/<mission>/latest               last completed outer-loop record
    mavilc/<vehicle>/ilc/<mission>/attitude/iter/<k>    inner (attitude) loop record (see below)
    mavilc/<vehicle>/ilc/<mission>/attitude/latest      last completed attitude record
    mavilc/<vehicle>/ilc/<mission>/summary              IterationSummary of the last iteration (JSON)

The ``attitude/...`` keys (``loop="attitude"``) hold the plant's attitude memory (eq. 4.78): with
``--learn-attitude`` and Zenoh enabled, ``sitl-plant`` puts one after each reset that commits an
iteration; ``<mission>`` is its ``--learn-mission``. They are parsed and stored like the others.

No stored key is a prefix of another stored key, so a storage may keep one file per key.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Literal

ROOT = "mavilc"
STORE_KEY_EXPR = f"{ROOT}/**/ilc/**"          # what the memory store (or a zenohd storage) keeps
TELEMETRY_STREAM_STATE = "state"
RecordLoop = Literal["position", "attitude"]
LOOPS: tuple[str, ...] = ("position", "attitude")

_CHUNK = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


class InvalidKeyError(ValueError):
    """A vehicle id, mission name, stream or key expression that is not a valid mavilc key."""


def validate_chunk(value: str, what: str) -> str:
    """Return ``value`` if it is a valid single key chunk, else raise ``InvalidKeyError`` saying why."""
    if not isinstance(value, str) or not _CHUNK.fullmatch(value):
        raise InvalidKeyError(
            f"invalid {what} {value!r}: use 1-64 characters of A-Z a-z 0-9 _ -, starting with a letter or digit"
        )
    return value


def _loop_part(loop: str) -> str:
    if loop not in LOOPS:
        raise InvalidKeyError(f"unknown record loop {loop!r}; known: {', '.join(LOOPS)}")
    return "" if loop == "position" else "/attitude"


def mission_prefix(vehicle: str, mission: str) -> str:
    """Key prefix of one vehicle's memory of one mission."""
    return f"{ROOT}/{validate_chunk(vehicle, 'vehicle id')}/ilc/{validate_chunk(mission, 'mission name')}"


def iteration_key(vehicle: str, mission: str, k: int, loop: str = "position") -> str:
    """``mavilc/<vehicle>/ilc/<mission>[/attitude]/iter/<k>``."""
    if not isinstance(k, int) or isinstance(k, bool) or k < 0:
        raise InvalidKeyError(f"iteration index must be an int >= 0, got {k!r}")
    return f"{mission_prefix(vehicle, mission)}{_loop_part(loop)}/iter/{k}"


def iterations_selector(vehicle: str, mission: str, loop: str = "position") -> str:
    """``mavilc/<vehicle>/ilc/<mission>[/attitude]/iter/*``: every stored iteration of a mission."""
    return f"{mission_prefix(vehicle, mission)}{_loop_part(loop)}/iter/*"


def latest_key(vehicle: str, mission: str, loop: str = "position") -> str:
    """``mavilc/<vehicle>/ilc/<mission>[/attitude]/latest``."""
    return f"{mission_prefix(vehicle, mission)}{_loop_part(loop)}/latest"


def summary_key(vehicle: str, mission: str) -> str:
    """``mavilc/<vehicle>/ilc/<mission>/summary``."""
    return f"{mission_prefix(vehicle, mission)}/summary"


def telemetry_key(vehicle: str, stream: str = TELEMETRY_STREAM_STATE) -> str:
    """``mavilc/<vehicle>/telemetry/<stream>``."""
    return f"{ROOT}/{validate_chunk(vehicle, 'vehicle id')}/telemetry/{validate_chunk(stream, 'telemetry stream')}"


def telemetry_selector(vehicle: str | None = None) -> str:
    """Telemetry of one vehicle, or of every vehicle when ``vehicle`` is None."""
    v = "*" if vehicle is None else validate_chunk(vehicle, "vehicle id")
    return f"{ROOT}/{v}/telemetry/*"


def summary_selector(vehicle: str | None = None) -> str:
    """Key of the per-iteration summary of one vehicle's mission."""
    v = "*" if vehicle is None else validate_chunk(vehicle, "vehicle id")
    return f"{ROOT}/{v}/ilc/*/summary"


def missions_selector(vehicle: str | None = None) -> str:
    """Every latest outer-loop record of a vehicle (or of all vehicles): one per mission."""
    v = "*" if vehicle is None else validate_chunk(vehicle, "vehicle id")
    return f"{ROOT}/{v}/ilc/*/latest"


@dataclass(frozen=True)
class MemoryKey:
    """A parsed stored key: which vehicle, mission, loop, and what it holds."""

    vehicle: str
    mission: str
    kind: Literal["iteration", "latest", "summary"]
    loop: str = "position"
    k: int | None = None

    def key(self) -> str:
        if self.kind == "iteration":
            assert self.k is not None
            return iteration_key(self.vehicle, self.mission, self.k, self.loop)
        if self.kind == "latest":
            return latest_key(self.vehicle, self.mission, self.loop)
        return summary_key(self.vehicle, self.mission)


_K = re.compile(r"0|[1-9][0-9]{0,9}")


def parse_memory_key(key: str) -> MemoryKey:
    """Parse a concrete stored key (no wildcards); raise ``InvalidKeyError`` for anything else."""
    parts = str(key).split("/")
    if len(parts) < 5 or parts[0] != ROOT or parts[2] != "ilc":
        raise InvalidKeyError(f"not a mavilc memory key: {key!r}")
    vehicle = validate_chunk(parts[1], "vehicle id")
    mission = validate_chunk(parts[3], "mission name")
    rest = parts[4:]
    loop = "position"
    if rest[0] == "attitude":
        loop, rest = "attitude", rest[1:]
    if rest == ["latest"]:
        return MemoryKey(vehicle, mission, "latest", loop)
    if rest == ["summary"] and loop == "position":
        return MemoryKey(vehicle, mission, "summary", loop)
    if len(rest) == 2 and rest[0] == "iter" and _K.fullmatch(rest[1]):
        return MemoryKey(vehicle, mission, "iteration", loop, int(rest[1]))
    raise InvalidKeyError(f"not a mavilc memory key: {key!r}")


def parse_telemetry_key(key: str) -> tuple[str, str]:
    """``mavilc/<vehicle>/telemetry/<stream>`` -> (vehicle, stream)."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != ROOT or parts[2] != "telemetry":
        raise InvalidKeyError(f"not a mavilc telemetry key: {key!r}")
    return validate_chunk(parts[1], "vehicle id"), validate_chunk(parts[3], "telemetry stream")


def parse_vehicle_mission(text: str) -> tuple[str, str]:
    """``"<vehicle>/<mission>"`` (the ``--warm-start-from`` argument) -> (vehicle, mission)."""
    parts = str(text).split("/")
    if len(parts) != 2:
        raise InvalidKeyError(f"expected <vehicle>/<mission>, got {text!r}")
    return validate_chunk(parts[0], "vehicle id"), validate_chunk(parts[1], "mission name")
