"""``ilc-gcs memory ls|show|export|plot`` and ``ilc-gcs watch`` (argparse registration + handlers).

Each subcommand sets ``func(args) -> int`` (exit status) with ``set_defaults``. They talk to the
memory through Zenoh; ``--store-root DIR`` embeds a store over that directory in the command's own
session, so memory on disk can be inspected with nothing else running.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path
from typing import Any, Callable, Iterator, TypeAlias

import numpy as np
from numpy.typing import NDArray

from ilc_gcs.memory.client import MemoryClient, MemoryClientError
from ilc_gcs.memory.watch import watch
from protocol.memory_key import SigningKeyError, add_memory_key_argument, load_memory_key
from protocol.records import IterationRecord, RecordError, encode_record
from protocol.zenoh_config import ZenohConfigError, add_zenoh_arguments, open_session, options_from_args
from protocol.zenoh_keys import InvalidKeyError, iteration_key, latest_key, parse_vehicle_mission

Handler = Callable[[argparse.Namespace, MemoryClient], int]
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"   # subscriptable for mypy only


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[MemoryClient]:
    fleet_key = load_memory_key(args.memory_key)
    with open_session(options_from_args(args)) as opened:
        store = None
        if getattr(args, "store_root", None) is not None:
            from ilc_gcs.memory.store import MemoryStore
            store = MemoryStore(opened.session, args.store_root, fleet_key=fleet_key).start()
        try:
            yield MemoryClient(opened.session, timeout_s=args.timeout, fleet_key=fleet_key)
        finally:
            if store is not None:
                store.close()


def _target(text: str) -> tuple[str, str]:
    try:
        return parse_vehicle_mission(text)
    except InvalidKeyError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _record(client: MemoryClient, args: argparse.Namespace) -> IterationRecord:
    vehicle, mission = args.target
    if args.k is None:
        rec = client.latest(vehicle, mission, args.loop)
        if rec is None:
            raise MemoryClientError(f"no memory for {vehicle}/{mission} ({args.loop} loop)")
        return rec
    return client.get(vehicle, mission, args.k, args.loop)


def cmd_ls(args: argparse.Namespace, client: MemoryClient) -> int:
    """ilc-gcs memory ls: the missions and iterations in memory."""
    if args.target is None:
        for vehicle, mission in client.missions(args.vehicle):
            try:
                rec = client.latest(vehicle, mission)
                print(f"{vehicle}/{mission}  latest k={rec.k}  law={rec.law}  " if rec else f"{vehicle}/{mission}  -")
            except RecordError as exc:
                print(f"{vehicle}/{mission}  latest REFUSED: {exc}")
        return 0
    vehicle, mission = args.target
    bad = 0
    for k in client.list(vehicle, mission, args.loop):
        try:
            print(client.get(vehicle, mission, k, args.loop).summary.progress_line(f"{vehicle}/{mission}"))
        except RecordError as exc:
            bad += 1
            print(f"{vehicle}/{mission} iter {k:3d}  REFUSED: {exc}")
    return 1 if bad else 0


def _describe(rec: IterationRecord) -> dict[str, Any]:
    def stats(a: NDArray[np.float64]) -> dict[str, float]:
        return {"min": float(a.min()), "max": float(a.max()), "max_abs": float(np.abs(a).max())}
    return {
        "vehicle_id": rec.vehicle_id, "mission": rec.mission, "loop": rec.loop, "k": rec.k, "law": rec.law,
        "schema_version": rec.schema_version, "created_unix_s": rec.created_unix_s, "gains": rec.gains,
        "schedule": rec.schedule, "n_samples": rec.n_samples, "t_s": [float(rec.t_s[0]), float(rec.t_s[-1])],
        "summary": rec.summary.to_dict(), "mission_params": rec.mission_params, "vehicle_params": rec.vehicle_params,
        "inputs": {n: {"unit": rec.units[n], **stats(a)} for n, a in rec.inputs.items()},
        "errors": {n: {"unit": rec.units[n], **stats(a)} for n, a in rec.errors.items()},
    }


def cmd_show(args: argparse.Namespace, client: MemoryClient) -> int:
    """ilc-gcs memory show: one record's header and summary."""
    rec = _record(client, args)
    key = iteration_key(rec.vehicle_id, rec.mission, rec.k, rec.loop) if args.k is not None else \
        latest_key(rec.vehicle_id, rec.mission, rec.loop)
    print(json.dumps({**_describe(rec), "signature": client.signers[key]}, indent=2))
    return 0


def export_record(rec: IterationRecord, path: Path, fmt: str, fleet_key: bytes | None = None) -> None:
    """Write a record as npz (arrays + metadata JSON, no pickle), csv, json or the raw record bytes
    (signed again with ``fleet_key`` if given: the same bytes as the signed record fetched)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    channels: dict[str, Any] = {"t_s": rec.t_s, **rec.inputs, **rec.errors}
    if fmt == "npz":
        np.savez(path, metadata_json=np.array(json.dumps(_describe(rec))), **channels)
    elif fmt == "csv":
        cols = list(channels)
        header = ",".join(f"{c}[{rec.units[c]}]" for c in cols)
        np.savetxt(path, np.column_stack([channels[c] for c in cols]), delimiter=",", header=header,
                   comments="", fmt="%.17g")
    elif fmt == "json":
        path.write_text(json.dumps({**_describe(rec), "arrays": {n: a.tolist() for n, a in channels.items()}}))
    elif fmt == "raw":
        path.write_bytes(encode_record(rec, fleet_key))
    else:
        raise ValueError(f"unknown export format {fmt!r}")


def cmd_export(args: argparse.Namespace, client: MemoryClient) -> int:
    """ilc-gcs memory export: a record's arrays to npz, csv, json or the raw bytes."""
    rec = _record(client, args)
    fmt = args.format or (args.out.suffix.lstrip(".") if args.out.suffix.lstrip(".") in FORMATS else "npz")
    export_record(rec, args.out, fmt, client.fleet_key)
    print(f"wrote {args.out} ({fmt}, {rec.vehicle_id}/{rec.mission} k={rec.k})")
    return 0


def cmd_plot(args: argparse.Namespace, client: MemoryClient) -> int:
    """ilc-gcs memory plot: convergence and learned inputs as PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vehicle, mission = args.target
    summaries = []
    for k in client.list(vehicle, mission, args.loop):
        try:
            summaries.append(client.get(vehicle, mission, k, args.loop).summary)
        except RecordError as exc:
            print(f"warning: skipping iteration {k}: {exc}", file=sys.stderr)
    rec = _record(client, args)
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 9))
    ks = [s.k for s in summaries]
    for name in ("e_x_m", "e_y_m", "e_z_m"):
        ax1.semilogy(ks, [max(getattr(s, name), 1e-12) for s in summaries], "o-", label=f"max |{name}|")
    ax1.set_xlabel("iteration k"), ax1.set_ylabel("m"), ax1.legend(), ax1.grid(True)
    for name, a in rec.errors.items():
        ax2.plot(rec.t_s, a, label=f"{name} [{rec.units[name]}]")
    ax2.set_title(f"errors, k={rec.k}"), ax2.set_xlabel("t [s]"), ax2.legend(), ax2.grid(True)
    for name, a in rec.inputs.items():
        ax3.plot(rec.t_s, a, label=f"{name} [{rec.units[name]}]")
    ax3.set_title(f"learned inputs, k={rec.k}"), ax3.set_xlabel("t [s]"), ax3.legend(fontsize=7), ax3.grid(True)
    fig.suptitle(f"{vehicle}/{mission} ({rec.law})")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    plt.close(fig)
    print(f"wrote {args.out} ({len(summaries)} iterations)")
    return 0


FORMATS = ("npz", "csv", "json", "raw")


def _run(handler: Handler) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        try:
            with _client(args) as client:
                return int(handler(args, client))
        except (MemoryClientError, RecordError, ZenohConfigError, SigningKeyError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return run


def _common(p: argparse.ArgumentParser, target_required: bool) -> None:
    p.add_argument("target", type=_target, nargs=None if target_required else "?", metavar="VEHICLE/MISSION",
                   help="which memory, e.g. quad1/square")
    p.add_argument("--loop", choices=("position", "attitude"), default="position",
                   help="outer position loop (ground station) or inner attitude loop (plant)")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the store (default 2)")
    p.add_argument("--store-root", type=Path, default=None, metavar="DIR",
                   help="serve this store directory from an embedded store instead of a running one")
    add_memory_key_argument(p)
    add_zenoh_arguments(p)


def _record_command(sub: Subparsers, name: str, help_: str, handler: Handler,
                    out_help: str | None = None,
                    k_help: str = "iteration (default: latest)") -> argparse.ArgumentParser:
    p = sub.add_parser(name, help=help_)
    _common(p, target_required=True)
    p.add_argument("--k", type=int, default=None, help=k_help)
    if out_help is not None:
        p.add_argument("--out", type=Path, required=True, help=out_help)
    p.set_defaults(func=_run(handler))
    return p


def add_memory_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Register ``memory ls|show|export|plot`` on an ``ilc-gcs`` subparsers object."""
    mem = subparsers.add_parser("memory", help="inspect iteration memory stored over Zenoh",
                                description="Inspect the iteration memory kept by the store.")
    sub = mem.add_subparsers(dest="memory_command", required=True)
    ls = sub.add_parser("ls", help="list missions, or the iterations of one mission",
                        description="Without a target: every vehicle/mission with memory. "
                                    "With one: a line per iteration.")
    _common(ls, target_required=False)
    ls.add_argument("--vehicle", default=None, help="only missions of this vehicle")
    ls.set_defaults(func=_run(cmd_ls))
    _record_command(sub, "show", "print one record's metadata and channel ranges as JSON", cmd_show)
    exp = _record_command(sub, "export", "write one record to npz/csv/json/raw", cmd_export, "output file")
    exp.add_argument("--format", choices=FORMATS, default=None, help="default: from the file suffix, else npz")
    _record_command(sub, "plot", "PNG of error convergence over k and one record's errors and inputs", cmd_plot,
                    "output PNG", "iteration to plot in detail (default: latest)")
    return mem


def cmd_watch(args: argparse.Namespace) -> int:
    """ilc-gcs watch: live telemetry and iteration lines from Zenoh."""
    try:
        with open_session(options_from_args(args)) as opened:
            n = watch(opened.session, args.vehicle, args.duration, args.count,
                      telemetry=not args.no_telemetry, summaries=not args.no_summaries, max_rate_hz=args.max_rate)
    except ZenohConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"# {n} line(s)", file=sys.stderr)
    return 0


def add_watch_parser(subparsers: Subparsers) -> argparse.ArgumentParser:
    """Register ``watch`` on an ``ilc-gcs`` subparsers object."""
    w = subparsers.add_parser("watch", help="print live telemetry and iteration summaries from Zenoh",
                              description="Print telemetry and iteration-summary lines as they arrive.")
    w.add_argument("--vehicle", default=None, help="only this vehicle (default: all)")
    w.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    w.add_argument("--count", type=int, default=None, help="stop after this many lines")
    w.add_argument("--max-rate", type=float, default=0.0, help="at most this many telemetry lines/s per vehicle")
    w.add_argument("--no-telemetry", action="store_true", help="summaries only")
    w.add_argument("--no-summaries", action="store_true", help="telemetry only")
    add_zenoh_arguments(w)
    w.set_defaults(func=cmd_watch)
    return w


def main(argv: list[str] | None = None) -> int:
    """Standalone ``python -m ilc_gcs.memory.cli memory ...|watch ...`` (same as under ``ilc-gcs``)."""
    p = argparse.ArgumentParser(prog="python -m ilc_gcs.memory.cli", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    add_memory_parser(sub)
    add_watch_parser(sub)
    args = p.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
