"""``ilc-gcs fly`` and the Zenoh iteration memory: options, the store, resume / warm start, the sink.

Store modes: by default a ``MemoryStore`` over ``--store-root`` (default ~/.local/share/mavilc/store)
runs embedded in the ground station's own Zenoh session (a loopback peer unless ``--zenoh-*`` say
otherwise, so ``ilc-gcs watch`` / ``memory`` can connect to it); ``--no-store`` uses an external
store (``mavilc-store``, or a zenohd storage) reached through the session; ``--no-memory`` keeps
nothing.

Before the vehicle is touched (no parameter set, nothing armed) ``initial_memory()`` decides
where learning starts:

* ``--resume``: the latest record of VEHICLE/MISSION, restored exactly; the run continues at
  iteration k+1. No memory yet: a message, and the run starts at iteration 1. A record that
  is corrupt, of an unknown version, or does not fit the mission is refused (``MemorySetupError``).
* ``--warm-start-from V/M``: the learned inputs u of V/M's latest record only (k, e, de and the
  schedule start fresh); missing or unfit memory is refused.
* neither: a fresh run. If VEHICLE/MISSION already holds records of an earlier run, the run is
  refused (nothing learned is thrown away by accident) unless ``--fresh`` says to discard them;
  they are then deleted first (with a note) so the store never mixes two runs.

After each completed iteration the sink puts the record and waits for the store to serve it
back (so a printed progress line means a durable record), then publishes the summary. If the
store fails, the run ends there (``IterationAborted``: the vehicle is stopped safely).
"""
from __future__ import annotations

import argparse
import math
import re
import time
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.memory_key import SigningKeyError, add_memory_key_argument, load_memory_key
from protocol.records import RecordError
from protocol.zenoh_config import OpenedSession, ZenohConfigError, add_zenoh_arguments, open_session, options_from_args
from protocol.zenoh_keys import (
    InvalidKeyError,
    iteration_key,
    latest_key,
    mission_prefix,
    parse_vehicle_mission,
    summary_key,
    validate_chunk,
)

from ..learning.memory import IterationMemory
from ..memory.client import MemoryClient, MemoryClientError
from ..memory.store import MemoryStore
from ..memory.store.cli import DEFAULT_ROOT
from ..memory.sync import (
    InputLimits,
    MemoryLimitError,
    MemoryMismatchError,
    RecordContext,
    check_input_limits,
    check_same_trajectory,
    memory_from_record,
    trajectory_digest,
    warm_memory_from_record,
)
from .runner import IterationAborted, IterationSink

DEFAULT_TIMEOUT_S = 10.0
_NOT_CHUNK = re.compile(r"[^A-Za-z0-9_-]")


class MemorySetupError(RuntimeError):
    """The memory cannot be used: bad options, no store, a refused or unfit record. Nothing was flown."""


def _chunk(text: str) -> str:
    try:
        return validate_chunk(text, "vehicle id")
    except InvalidKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _vehicle_mission(text: str) -> tuple[str, str]:
    try:
        return parse_vehicle_mission(text)
    except InvalidKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def add_memory_arguments(parser: argparse.ArgumentParser) -> None:
    """--vehicle-id, --resume | --warm-start-from, --store-root | --no-store | --no-memory, --zenoh-*."""
    g = parser.add_argument_group("iteration memory (Zenoh)")
    g.add_argument("--vehicle-id", type=_chunk,
                   help="vehicle name in the memory keys (default: sys<MAVLink system id>)")
    start = g.add_mutually_exclusive_group()
    start.add_argument("--resume", action="store_true",
                       help="continue the mission after its last stored iteration (none stored: start at 1)")
    start.add_argument("--warm-start-from", type=_vehicle_mission, metavar="VEHICLE/MISSION",
                       help="start from the learned inputs of another vehicle's (or mission's) latest record")
    g.add_argument("--fresh", action="store_true",
                   help="start over at iteration 1 even if VEHICLE/MISSION has memory: its old records are deleted")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--store-root", type=Path, metavar="DIR",
                       help=f"directory of the embedded store (default {DEFAULT_ROOT})")
    where.add_argument("--no-store", action="store_true",
                       help="no embedded store: use mavilc-store or a zenohd storage reached through Zenoh")
    where.add_argument("--no-memory", action="store_true", help="keep no iteration memory (no Zenoh session)")
    add_memory_key_argument(g)
    g.add_argument("--memory-timeout", type=float, default=DEFAULT_TIMEOUT_S,
                   help=f"seconds to wait for the store to answer / confirm a record (default {DEFAULT_TIMEOUT_S:g})")
    add_zenoh_arguments(parser)


def mission_key_name(name: str) -> str:
    """The mission name as a key chunk: characters outside A-Z a-z 0-9 _ - become '-', at most 64."""
    out = _NOT_CHUNK.sub("-", name).lstrip("-_")[:64]
    return out or "mission"


def _plain(obj: Any) -> dict[str, Any]:
    return {f.name: getattr(obj, f.name) for f in fields(obj)} if is_dataclass(obj) else {"name": str(obj)}


def record_context(vehicle_id: str, mission: str, learner: Any, lcfg: Any, profile: Any, traj: Any,
                   system_id: int, heartbeat: Any, source: str) -> RecordContext:
    """What every record of this run carries besides the memory: law, gains, mission, vehicle facts."""
    gains = {**learner.law.gains.as_dict(), "kp_xyz": list(lcfg.gains.kp_xyz), "kd_xyz": list(lcfg.gains.kd_xyz)}
    schedule = {"name": learner.law.config.schedule.name, **_plain(learner.law.config.schedule)}
    t = learner.grid_t_s
    mission_params = {
        "name": traj.name, "source": source, "duration_s": float(traj.duration_s),
        "time_scale": float(getattr(traj.base, "factor", 1.0)),
        "origin_up_m": float(traj.offset_up_m), "initial_pos_m": [float(v) for v in traj.initial_pos_m],
        "n_samples": int(len(t)), "dt_s": float(t[1] - t[0]), "trajectory_sha256": trajectory_digest(traj, t),
        "learner": {"control_rate_hz": lcfg.control_rate_hz, "qfilter_hz": lcfg.qfilter_hz,
                    "lead_samples": list(lcfg.leads), "thrust_headroom": lcfg.thrust_headroom,
                    "compensate_yaw": lcfg.compensate_yaw, "gravity_m_s2": lcfg.gravity_m_s2, "yaw_rad": lcfg.yaw_rad},
    }
    vehicle_params = {
        "profile": profile.name, "lockstep": bool(profile.lockstep), "mavlink_system_id": int(system_id),
        "mav_autopilot": int(heartbeat.autopilot), "mav_type": int(heartbeat.type),
        "hover_thrust_norm": float(profile.thrust.hover_thrust_norm),
        "max_specific_thrust_m_s2": float(profile.thrust.max_specific_thrust_m_s2),
    }
    return RecordContext(vehicle_id, mission, lcfg.law, gains, schedule, mission_params, vehicle_params)


def refuse_out_of_limits(memory: IterationMemory | None, limits: InputLimits) -> None:
    """Before arming, with or without a key: ``MemorySetupError`` if the starting memory's learned inputs exceed
    the vehicle's limits (``check_input_limits``)."""
    if memory is None:
        return
    try:
        check_input_limits(memory, limits)
    except MemoryLimitError as exc:
        raise MemorySetupError(f"refusing the memory: {exc}") from exc


class FlyMemory:
    """The ground station's Zenoh session, its embedded store (if any) and the memory client."""

    def __init__(self, opened: OpenedSession, store: MemoryStore | None, args: argparse.Namespace,
                 fleet_key: bytes | None = None) -> None:
        self.opened = opened
        self.store = store
        self.args = args
        self.timeout_s = float(args.memory_timeout)
        self.client = MemoryClient(opened.session, timeout_s=self.timeout_s, fleet_key=fleet_key)
        self.vehicle_id = ""
        self.mission = ""

    @classmethod
    def open(cls, args: argparse.Namespace) -> "FlyMemory | None":
        """Open the session (and the embedded store) the options ask for; None with --no-memory."""
        if args.no_memory:
            if args.resume or args.warm_start_from is not None:
                raise MemorySetupError("--no-memory cannot be combined with --resume or --warm-start-from")
            return None
        if not (math.isfinite(args.memory_timeout) and args.memory_timeout > 0):
            raise MemorySetupError(f"--memory-timeout must be > 0, got {args.memory_timeout}")
        try:
            fleet_key = load_memory_key(args.memory_key)
            opened = open_session(options_from_args(args))
        except (ZenohConfigError, SigningKeyError) as exc:
            raise MemorySetupError(str(exc)) from exc
        store = None
        try:
            if not args.no_store:
                root = args.store_root if args.store_root is not None else DEFAULT_ROOT
                store = MemoryStore(opened.session, root, fleet_key=fleet_key).start()
                where = f"embedded store at {root} ({len(store.disk.keys())} keys)"
            else:
                where = "external store through Zenoh"
        except OSError as exc:
            opened.close()
            raise MemorySetupError(f"cannot open the store directory: {exc}") from exc
        signed = "records signed with the fleet key, unsigned refused" if fleet_key else "records unsigned"
        print(f"memory: {where}; {signed}; zenoh {','.join(opened.listen) or 'no listener'}"
              f"{' -> ' + ','.join(args.zenoh_connect) if args.zenoh_connect else ''}", flush=True)
        return cls(opened, store, args, fleet_key)

    def close(self) -> None:
        if self.store is not None:
            self.store.close()
        self.opened.close()

    def __enter__(self) -> "FlyMemory":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # ----- before flying -----
    def initial_memory(self, system_id: int, mission: str, t_s: NDArray[np.float64],
                       channels: tuple[str, ...], law: str,
                       trajectory_sha256: str | None = None) -> IterationMemory | None:
        """Resume / warm start / fresh, as the options say; raise ``MemorySetupError`` to refuse."""
        self.vehicle_id = self.args.vehicle_id or f"sys{int(system_id)}"
        self.mission = mission_key_name(mission)
        v, m = self.vehicle_id, self.mission
        if self.args.resume and self.args.fresh:
            raise MemorySetupError("--resume and --fresh contradict each other")
        try:
            self.client.wait_for_store(latest_key(v, m))
            if self.args.resume:
                return self._resume(t_s, channels, law, trajectory_sha256)
            memory = self._warm(t_s, channels) if self.args.warm_start_from is not None else None
            self._replace_existing()
            if memory is None:
                print(f"memory: {v}/{m}: fresh start at iteration 1", flush=True)
            return memory
        except MemoryMismatchError as exc:
            raise MemorySetupError(f"memory does not fit this mission: {exc}") from exc
        except MemoryClientError as exc:
            raise MemorySetupError(str(exc)) from exc

    def _refused(self, key: str) -> list[str]:
        """Why the embedded store skipped stored files under ``key`` (empty for an external store)."""
        if self.store is None:
            return []
        return [f"{r.key}: {r.reason}" for r in self.store.rejected if r.key == key or r.key.startswith(key + "/")]

    def _latest(self, v: str, m: str, what: str) -> Any:
        key = latest_key(v, m)
        try:
            record = self.client.latest(v, m)
        except RecordError as exc:
            raise MemorySetupError(f"refusing to {what}: {exc}") from exc
        bad = self._refused(key)
        if record is None and bad:
            raise MemorySetupError(f"refusing to {what}: the store refused {bad[0]}")
        return record

    def _resume(self, t_s: NDArray[np.float64], channels: tuple[str, ...], law: str,
                trajectory_sha256: str | None) -> IterationMemory | None:
        v, m = self.vehicle_id, self.mission
        t0 = time.perf_counter()
        record = self._latest(v, m, "resume")
        for why in self._refused(mission_prefix(v, m)):
            print(f"memory: warning: the store refused {why}", flush=True)
        if record is None:
            ks = self.client.list(v, m)
            if ks:
                raise MemorySetupError(f"refusing to resume: {v}/{m} has iteration records {ks} but no valid "
                                       f"{latest_key(v, m)}")
            print(f"memory: no memory for {v}/{m} yet: starting at iteration 1", flush=True)
            return None
        if trajectory_sha256 is not None:
            check_same_trajectory(record, trajectory_sha256)
        memory = memory_from_record(record, channels, t_s)
        ms = 1e3 * (time.perf_counter() - t0)
        note = "" if record.law == law else f" (it was learned with law {record.law})"
        print(f"memory: resuming {v}/{m} after iteration {record.k}{note}: next is iteration {record.k + 1} "
              f"(record fetched, checked and restored in {ms:.1f} ms)", flush=True)
        return memory

    def _warm(self, t_s: NDArray[np.float64], channels: tuple[str, ...]) -> IterationMemory:
        src_v, src_m = self.args.warm_start_from
        record = self._latest(src_v, src_m, "warm-start")
        if record is None:
            raise MemorySetupError(f"no memory to warm-start from: nothing stored at {latest_key(src_v, src_m)}")
        memory = warm_memory_from_record(record, channels, t_s)
        print(f"memory: warm start of {self.vehicle_id}/{self.mission} from {src_v}/{src_m} after its iteration "
              f"{record.k} (learned inputs only): starting at iteration 1", flush=True)
        return memory

    def _replace_existing(self) -> None:
        v, m = self.vehicle_id, self.mission
        ks = self.client.list(v, m)
        has_latest = (v, m) in self.client.missions(v)
        if not ks and not has_latest:
            return
        held = f"iterations {ks[0]}..{ks[-1]}" if ks else "a latest record"
        if not self.args.fresh:
            raise MemorySetupError(f"{v}/{m} holds {held} of an earlier run: pass --resume to continue it, "
                                   f"--fresh to discard it, or another --vehicle-id")
        print(f"memory: {v}/{m} holds {held} of an earlier run; --fresh: this run replaces them", flush=True)
        for key in [latest_key(v, m), summary_key(v, m), *(iteration_key(v, m, k) for k in ks)]:
            self.opened.session.delete(key)
        deadline = time.monotonic() + self.timeout_s
        while self.client.list(v, m) or (v, m) in self.client.missions(v):
            if time.monotonic() > deadline:
                raise MemorySetupError(f"the store did not delete the old records of {v}/{m} within "
                                       f"{self.timeout_s:g} s")
            time.sleep(0.02)

    # ----- while flying -----
    def sink(self, context: RecordContext, then: IterationSink | None = None) -> IterationSink:
        """After each completed iteration: put its record (confirmed durable), publish its summary."""
        def put(k: int, memory: IterationMemory, outcome: Any) -> None:
            try:
                self.client.put_record(context.record(memory, outcome.summary))
                self.client.publish_summary(context.vehicle_id, context.mission, outcome.summary)
            except (MemoryClientError, RecordError) as exc:
                raise IterationAborted(f"iteration {k} could not be stored: {exc}") from exc
            if then is not None:
                then(k, memory, outcome)
        return put
