"""One UDP relay between a plant and a ground station for tests; a policy decides what each datagram becomes.

Plant (``--out udpout:127.0.0.1:<relay.port>``) <-> relay <-> GCS (``udpin:127.0.0.1:<gcs_port>``) on
one socket: datagrams from the GCS's address go to the plant, all others to the GCS (the plant's
address is learned from its first datagram). For each datagram the policy returns what to deliver
onward and after how long: nothing (dropped), the datagram (perhaps delayed), a rewritten one,
two copies, or the datagram and one injected after it. Deliveries are sent in time order (ties in
the order returned). Policies here: :class:`LossyPolicy` (loss, duplication, reordering, delay,
seeded); tests define their own (faults at a stamp, an attacker).
"""
from __future__ import annotations

import heapq
import random
import select
import socket
import threading
import time
from dataclasses import dataclass
from typing import Protocol, Sequence

TO_PLANT, TO_GCS = "to_plant", "to_gcs"


class RelayPolicy(Protocol):
    """What one datagram going ``direction`` (TO_PLANT or TO_GCS) becomes: (delay_s, bytes) to deliver."""

    def route(self, direction: str, data: bytes) -> Sequence[tuple[float, bytes]]: ...


class UdpRelay(threading.Thread):
    """The relay thread; ``counts`` says how many datagrams it received and sent."""

    def __init__(self, gcs_port: int, policy: RelayPolicy, rcvbuf_bytes: int = 4 * 1024 * 1024) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        self.sock.bind(("127.0.0.1", 0))
        self.port = int(self.sock.getsockname()[1])
        self.gcs = ("127.0.0.1", gcs_port)
        self.plant: tuple[str, int] | None = None
        self.policy = policy
        self.counts = {"received": 0, "sent": 0}
        self._queue: list[tuple[float, int, bytes, tuple[str, int]]] = []
        self._n = 0
        self._closing = threading.Event()

    def _take(self, data: bytes, addr: tuple[str, int]) -> None:
        if addr == self.gcs:
            direction, dest = TO_PLANT, self.plant
        else:
            self.plant = addr
            direction, dest = TO_GCS, self.gcs
        if dest is None:
            return
        self.counts["received"] += 1
        now = time.monotonic()
        for delay_s, out in self.policy.route(direction, data):
            self._n += 1
            heapq.heappush(self._queue, (now + delay_s, self._n, out, dest))

    def _send_due(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, data, dest = heapq.heappop(self._queue)
            try:
                self.sock.sendto(data, dest)
                self.counts["sent"] += 1
            except OSError:
                pass

    def run(self) -> None:
        while not self._closing.is_set():
            self._send_due()
            wait = 0.05 if not self._queue else max(0.0, self._queue[0][0] - time.monotonic())
            if select.select([self.sock], [], [], wait)[0]:
                try:
                    data, addr = self.sock.recvfrom(65535)
                except OSError:
                    continue
                self._take(data, (str(addr[0]), int(addr[1])))
                self._send_due()

    def close(self) -> None:
        self._closing.set()
        self.join(timeout=5)
        self.sock.close()


@dataclass(frozen=True)
class LinkFaults:
    """What LossyPolicy does to each datagram (probabilities 0..1, times in s)."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.003
    latency_s: float = 0.0
    jitter_s: float = 0.0


class LossyPolicy:
    """Both directions faulty, each with its own seeded random stream. Per datagram: dropped with
    probability ``drop``; otherwise delivered after ``latency_s`` +- ``jitter_s`` (uniform), plus
    ``reorder_s`` with probability ``reorder`` (so the datagrams behind it overtake it), and delivered
    a second time with probability ``duplicate``. Counts what it did."""

    def __init__(self, faults: LinkFaults, seed: int) -> None:
        self.faults = faults
        self.rng = {TO_PLANT: random.Random(seed * 2 + 1), TO_GCS: random.Random(seed * 2 + 2)}
        self.counts = {k: 0 for k in ("dropped", "duplicated", "reordered")}

    def route(self, direction: str, data: bytes) -> list[tuple[float, bytes]]:
        rng, f = self.rng[direction], self.faults
        if rng.random() < f.drop:
            self.counts["dropped"] += 1
            return []
        delay_s = f.latency_s + (rng.uniform(-f.jitter_s, f.jitter_s) if f.jitter_s else 0.0)
        if rng.random() < f.reorder:
            self.counts["reordered"] += 1
            delay_s += f.reorder_s
        out = [(delay_s, data)]
        if rng.random() < f.duplicate:
            self.counts["duplicated"] += 1
            out.append((delay_s, data))
        return out
