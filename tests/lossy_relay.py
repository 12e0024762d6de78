"""A UDP relay between a plant and a ground station that loses, duplicates, reorders and delays datagrams (for tests).

Plant (``--out udpout:127.0.0.1:<relay.port>``) <-> relay <-> GCS (``udpin:127.0.0.1:<gcs_port>``), both
directions faulty, each direction with its own seeded random stream. Per datagram: dropped with
probability ``drop``; otherwise delivered after ``latency_s`` +- ``jitter_s`` (uniform), plus
``reorder_s`` with probability ``reorder`` (so the datagrams behind it overtake it), and delivered
a second time with probability ``duplicate``. Counts what it did.
"""
from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkFaults:
    """What the relay does to each datagram (probabilities 0..1, times in s)."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.003
    latency_s: float = 0.0
    jitter_s: float = 0.0


class LossyRelay(threading.Thread):
    """One socket; datagrams from the GCS's address go to the plant, all others to the GCS."""

    def __init__(self, gcs_port: int, faults: LinkFaults, seed: int) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.gcs = ("127.0.0.1", gcs_port)
        self.plant: tuple[str, int] | None = None
        self.faults = faults
        self.rng = {"to_plant": random.Random(seed * 2 + 1), "to_gcs": random.Random(seed * 2 + 2)}
        self.counts = {k: 0 for k in ("received", "dropped", "duplicated", "reordered", "sent")}
        self._queue: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._n = 0
        self._closing = threading.Event()

    def _schedule(self, when: float, data: bytes, dest: tuple[str, int]) -> None:
        self._n += 1
        heapq.heappush(self._queue, (when, self._n, data, dest))

    def _take(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr == self.gcs:
            direction, dest = "to_plant", self.plant
        else:
            self.plant = addr
            direction, dest = "to_gcs", self.gcs
        if dest is None:
            return
        self.counts["received"] += 1
        rng, f = self.rng[direction], self.faults
        if rng.random() < f.drop:
            self.counts["dropped"] += 1
            return
        when = time.monotonic() + f.latency_s + (rng.uniform(-f.jitter_s, f.jitter_s) if f.jitter_s else 0.0)
        if rng.random() < f.reorder:
            self.counts["reordered"] += 1
            when += f.reorder_s
        self._schedule(when, data, dest)
        if rng.random() < f.duplicate:
            self.counts["duplicated"] += 1
            self._schedule(when, data, dest)

    def run(self) -> None:
        while not self._closing.is_set():
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, data, dest = heapq.heappop(self._queue)
                try:
                    self.sock.sendto(data, dest)
                    self.counts["sent"] += 1
                except OSError:
                    pass
            wait = 0.05 if not self._queue else max(0.0, self._queue[0][0] - time.monotonic())
            if select.select([self.sock], [], [], wait)[0]:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except OSError:
                    continue
                self._take(data, (str(addr[0]), int(addr[1])))

    def close(self) -> None:
        self._closing.set()
        self.join(timeout=5)
        self.sock.close()
