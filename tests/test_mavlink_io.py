"""protocol/mavlink_io.py: datagram framing against pymavlink's own parser, batching, one tlog writer."""
from __future__ import annotations

import random
import struct
from pathlib import Path

from protocol.mavlink_io import MAX_DATAGRAM_BYTES, Parser, TlogWriter, Writer, datagram_packets, mavlink


def _packets(rng: random.Random, mav: mavlink.MAVLink) -> list[bytes]:
    msgs = [mavlink.MAVLink_attitude_message(rng.randrange(1 << 30), rng.random(), 0.0, 0.0, 0.0, 0.0, 0.0),
            mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3),
            mavlink.MAVLink_statustext_message(4, b"x" * rng.randrange(1, 50), 0, 0),
            mavlink.MAVLink_local_position_ned_message(rng.randrange(1000), 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
    return [bytes(m.pack(mav, force_mavlink1=rng.random() < 0.2)) for m in rng.choices(msgs, k=rng.randrange(1, 6))]


def _decoded(data: bytes) -> list[tuple[str, bytes]]:
    rx = Parser(None)
    out = []
    for p in datagram_packets(data):
        try:
            m = rx.decode(p)
        except mavlink.MAVError:
            continue
        out.append((m.get_type(), bytes(m.get_msgbuf())))
    return out


def _pymavlink(data: bytes) -> list[tuple[str, bytes]]:
    ref = mavlink.MAVLink(None)
    ref.robust_parsing = True
    try:
        got = ref.parse_buffer(data) or []
    except mavlink.MAVError:
        got = []
    return [(m.get_type(), bytes(m.get_msgbuf())) for m in got if m.get_type() != "BAD_DATA"]


def test_datagram_framing_finds_what_pymavlinks_parser_finds() -> None:
    """Whole packets, garbage before and between them, a corrupted byte, a truncated tail: the same messages."""
    rng = random.Random(11)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    cases = 0
    for _ in range(400):
        parts = _packets(rng, mav)
        kind = rng.randrange(4)
        if kind == 1:
            parts.insert(rng.randrange(len(parts) + 1), bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9))))
        data = bytearray(b"".join(parts))
        if kind == 2:
            data[rng.randrange(len(data))] ^= 0xFF
        if kind == 3:
            data = data[:rng.randrange(1, len(data))]
        assert _decoded(bytes(data)) == _pymavlink(bytes(data)), (kind, bytes(data).hex())
        cases += kind == 0
    assert cases > 50


def test_a_batch_is_whole_packets_in_datagrams_no_larger_than_the_limit() -> None:
    sent: list[bytes] = []
    writer = Writer(sent.append)
    mav = mavlink.MAVLink(writer, srcSystem=1, srcComponent=1)
    writer.begin_batch()
    for i in range(40):
        mav.send(mavlink.MAVLink_statustext_message(4, b"batch %d" % i + b"." * 40, 0, 0))
    for chunk in writer.end_batch(MAX_DATAGRAM_BYTES):
        writer.write(chunk)
    assert len(sent) > 1 and all(len(d) <= MAX_DATAGRAM_BYTES for d in sent)
    texts = [m for d in sent for m in _pymavlink(d)]
    assert len(texts) == 40                                   # every packet whole, in order, one sequence
    assert [mavlink.MAVLink(None).decode(bytearray(b)).get_seq() for _, b in texts] == list(range(40))


def test_one_tlog_writer_records_in_mavutils_format(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    tlog = TlogWriter(str(path))
    msg = mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
    msg.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    tlog.record(msg)
    tlog.record(msg)
    tlog.close()
    raw = path.read_bytes()
    size = 8 + len(msg.get_msgbuf())
    assert len(raw) == 2 * size
    t_us = struct.unpack(">Q", raw[:8])[0]
    assert t_us & 3 == 0 and t_us > 1_600_000_000 * 10**6
    assert _pymavlink(raw[8:size])[0][0] == "HEARTBEAT"
