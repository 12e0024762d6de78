"""ilc-gcs: the ground station that learns a mission over MAVLink.

    ilc-gcs fly --connect udpin:0.0.0.0:14550 --mission takeoff --law spd --iterations 9
    ilc-gcs fly ... --vehicle-id q1 --resume   (continue from the memory kept in Zenoh)
    ilc-gcs memory ls            (iteration memory kept by the Zenoh store)
    ilc-gcs watch                (live telemetry and iteration summaries from Zenoh)
"""
from __future__ import annotations

import argparse
import sys

from ilc_gcs.fly.command import add_fly_parser


def build_parser() -> argparse.ArgumentParser:
    """The ``ilc-gcs`` parser: fly, memory ls|show|export|plot, watch."""
    parser = argparse.ArgumentParser(prog="ilc-gcs", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    add_fly_parser(sub)
    from ilc_gcs.memory.cli import add_memory_parser, add_watch_parser
    add_memory_parser(sub)
    add_watch_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ilc-gcs``; returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
