"""protocol/mavlink_io.py: datagram framing against pymavlink's own parser, batching, one tlog writer, the msgid
filter (accept_only) over real UDP on 127.0.0.1."""
from __future__ import annotations

import random
import struct
import time
from pathlib import Path

from protocol.mavlink_io import (
    MAX_DATAGRAM_BYTES,
    Endpoint,
    Parser,
    PeerRule,
    TlogWriter,
    Writer,
    datagram_packets,
    mavlink,
    packet_msgid,
    wait_readable,
)
from protocol.signing import SigningGuard, now_ticks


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


def test_the_msgid_peeked_from_the_header_is_the_one_decoded() -> None:
    """packet_msgid reads MAVLink 2's 24-bit id and MAVLink 1's byte, as decode does."""
    rng = random.Random(5)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    extra = [bytes(mavlink.MAVLink_actuator_output_status_message(1, 4, [0.5] * 32).pack(mav)),   # id 375: 3 bytes
             bytes(mavlink.MAVLink_statustext_message(4, b"v1", 0, 0).pack(mav, force_mavlink1=True))]
    seen = set()
    for p in [q for _ in range(30) for q in _packets(rng, mav)] + extra:
        packet = bytearray(p)
        assert packet_msgid(packet) == Parser(None).decode(bytearray(p)).get_msgId()
        seen.add((packet[0], packet_msgid(packet)))
    assert (mavlink.PROTOCOL_MARKER_V2, 375) in seen and any(marker == mavlink.PROTOCOL_MARKER_V1 for marker, _ in seen)


def _endpoint_pair(signing: SigningGuard | None = None) -> tuple[Endpoint, Endpoint]:
    def is_heartbeat(m: object) -> bool:
        return bool(m.get_type() == "HEARTBEAT")  # type: ignore[attr-defined]
    rx = Endpoint("udpin:127.0.0.1:0", 1, 1, PeerRule("peer", 5.0, is_heartbeat), lambda _: None, signing=signing)
    port = rx.conn.port.getsockname()[1]
    tx = Endpoint(f"udpout:127.0.0.1:{port}", 2, 1, PeerRule("peer", 5.0, is_heartbeat), lambda _: None)
    return rx, tx


def _receive_all(ep: Endpoint, want: int) -> list[object]:
    got: list[object] = []
    for _ in range(50):                               # bounded: 50 x 0.1 s
        got += ep.receive(0.1)
        if len(got) >= want:
            break
    return got


def test_accept_only_decodes_the_ids_asked_for_and_heartbeats_and_counts_the_rest() -> None:
    rx, tx = _endpoint_pair()
    try:
        rx.accept_only(frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))
        tx.send_batch([mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
                       mavlink.MAVLink_statustext_message(4, b"not read", 0, 0),
                       mavlink.MAVLink_attitude_message(10, 0.1, 0, 0, 0, 0, 0),
                       mavlink.MAVLink_local_position_ned_message(10, 1.0, 0, 0, 0, 0, 0)])
        got = _receive_all(rx, 2)
        assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]   # type: ignore[attr-defined]
        assert rx.unread == 2
        rx.accept_only(None)                          # all again
        tx.send(mavlink.MAVLink_statustext_message(4, b"read", 0, 0))
        assert [m.get_type() for m in _receive_all(rx, 1)] == ["STATUSTEXT"]   # type: ignore[attr-defined]
    finally:
        rx.close()
        tx.close()


def test_a_packet_dropped_unread_is_not_signature_checked_a_used_one_is() -> None:
    """Required signing: a forged ATTITUDE (accepted id) is rejected and counted; a forged STATUSTEXT
    (an id not read) is dropped by its msgid, never checked, never counted, never returned."""
    guard = SigningGuard(b"k" * 32, True, lambda _: None)
    rx, tx = _endpoint_pair(guard)
    try:
        rx.accept_only(frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE}))
        forger = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        forger.signing.secret_key, forger.signing.sign_outgoing, forger.signing.timestamp = b"w" * 32, True, now_ticks()
        sock = tx.conn.port
        dest = ("127.0.0.1", rx.conn.port.getsockname()[1])
        good = tx.mav                                 # unsigned sender: binds only with a signed heartbeat
        good.signing.secret_key, good.signing.sign_outgoing, good.signing.timestamp = b"k" * 32, True, now_ticks()
        sock.sendto(bytes(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(good)), dest)
        sock.sendto(bytes(mavlink.MAVLink_statustext_message(4, b"forged", 0, 0).pack(forger))
                    + bytes(mavlink.MAVLink_attitude_message(5, 0.1, 0, 0, 0, 0, 0).pack(forger))
                    + bytes(mavlink.MAVLink_attitude_message(6, 0.2, 0, 0, 0, 0, 0).pack(good)), dest)
        got = _receive_all(rx, 2)
        assert [(m.get_type(), getattr(m, "time_boot_ms", None)) for m in got] == [  # type: ignore[attr-defined]
            ("HEARTBEAT", None), ("ATTITUDE", 6)]
        assert guard.rejected["bad signature"] == 1 and rx.unread == 1
    finally:
        rx.close()
        tx.close()


def test_deferred_packets_are_decoded_when_asked_in_order() -> None:
    rx, tx = _endpoint_pair()
    try:
        assert rx.defer(frozenset({mavlink.MAVLINK_MSG_ID_DEBUG_VECT}))
        tx.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))        # binds the link
        for k in range(3):
            tx.send_batch([mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0),
                           mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", k, 1.0, 2.0, 3.0)])
        got = _receive_all(rx, 4)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] + ["ATTITUDE"] * 3    # type: ignore[attr-defined]
        later = rx.take_deferred()
        assert [(m.get_type(), m.time_usec) for m in later] == [("DEBUG_VECT", k) for k in range(3)]
        assert rx.take_deferred() == []
    finally:
        rx.close()
        tx.close()


def test_deferred_packets_on_a_signed_link_are_checked_late_and_a_replay_is_still_refused() -> None:
    """Required signing, DEBUG_VECT kept to be read later while the ATTITUDEs after each are checked at
    once (their stream's timestamp moves past it): the three genuine DEBUG_VECTs are accepted when
    taken, in order; a copy replayed at once (the same timestamp), a copy replayed after its stream moved
    on, one read at once before deferring and replayed, and one forged with another key are refused and
    counted; none moves the stream."""
    guard = SigningGuard(b"k" * 32, True, lambda _: None)
    rx, tx = _endpoint_pair(guard)
    try:
        good = tx.mav
        good.signing.secret_key, good.signing.sign_outgoing, good.signing.timestamp = b"k" * 32, True, now_ticks()
        forger = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
        forger.signing.secret_key, forger.signing.sign_outgoing, forger.signing.timestamp = b"w" * 32, True, now_ticks()
        sock, dest = tx.conn.port, ("127.0.0.1", rx.conn.port.getsockname()[1])

        def packed(msg: object, mav: object = good) -> bytes:
            return bytes(msg.pack(mav))  # type: ignore[attr-defined]

        def attitude(k: int) -> bytes:
            return packed(mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0))

        def truth(k: int) -> bytes:
            return packed(mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", k, 1.0, 2.0, 3.0))

        sock.sendto(packed(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)), dest)
        assert [m.get_type() for m in _receive_all(rx, 1)] == ["HEARTBEAT"]     # type: ignore[attr-defined]
        before = truth(9)                          # read at once (not deferred yet): checked, moves its stream
        sock.sendto(before, dest)
        assert [m.get_type() for m in _receive_all(rx, 1)] == ["DEBUG_VECT"]    # type: ignore[attr-defined]
        assert rx.defer(frozenset({mavlink.MAVLINK_MSG_ID_DEBUG_VECT}))
        sock.sendto(before, dest)                  # replayed, kept: refused by its stream's timestamp as it came
        first = attitude(0)
        truth0 = truth(0)                                                       # packed in the order sent
        sock.sendto(first + truth0, dest)
        sock.sendto(truth0, dest)                                               # replayed at once
        sock.sendto(attitude(1), dest)
        sock.sendto(truth(1) + truth0, dest)                                    # replayed after its stream moved on
        sock.sendto(packed(mavlink.MAVLink_debug_vect_message(b"TRUTH_NED", 7, 0.0, 0.0, 0.0), forger), dest)
        last = attitude(2)
        truth2 = truth(2)
        sock.sendto(last + truth2, dest)
        got = _receive_all(rx, 3)
        assert [m.get_type() for m in got] == ["ATTITUDE"] * 3                  # type: ignore[attr-defined]
        stream_ts = dict(rx.mav.signing.stream_timestamps)
        later = rx.take_deferred()
        assert [(m.get_type(), m.time_usec) for m in later] == [("DEBUG_VECT", k) for k in range(3)]
        assert guard.rejected["old timestamp"] == 3 and guard.rejected["bad signature"] == 1
        assert dict(rx.mav.signing.stream_timestamps) == stream_ts
        sock.sendto(attitude(3) + truth2, dest)                                 # replayed in a later batch
        assert [m.get_type() for m in _receive_all(rx, 1)] == ["ATTITUDE"]      # type: ignore[attr-defined]
        assert rx.take_deferred() == [] and guard.rejected["old timestamp"] == 4
    finally:
        rx.close()
        tx.close()


def test_a_read_of_only_deferred_or_unread_packets_is_read_past_so_empty_means_nothing_waits() -> None:
    """A datagram whose packets are all kept for later (defer) or dropped unread (accept_only) hands nothing over:
    receive(0, max_reads=1) reads on to the next one instead of returning [] as if the socket were empty. A link
    drained until [] (vehicles/clocked.py) stopped at the first datagram of deferred rotor outputs before: ArduCopter
    sends them alone at 100 Hz, so a backlog of seconds stayed unread and unseen (docs/real_autopilots.md)."""
    rx, tx = _endpoint_pair()
    try:
        rx.accept_only(frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}))
        assert rx.defer(frozenset({mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW}))
        tx.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))        # binds the link
        assert [m.get_type() for m in _receive_all(rx, 1)] == ["HEARTBEAT"]  # type: ignore[attr-defined]
        for k in range(5):          # one datagram each: rotor outputs (deferred), a text (unread), an attitude
            tx.send(mavlink.MAVLink_servo_output_raw_message(k, 0, *([1500] * 8)))
            tx.send(mavlink.MAVLink_statustext_message(4, b"not read", 0, 0))
            tx.send(mavlink.MAVLink_attitude_message(k, 0.1, 0, 0, 0, 0, 0))
        assert wait_readable(rx.fds(), 2.0)
        time.sleep(0.2)             # all 15 datagrams in rx's socket (loopback), none read yet
        got: list[object] = []
        for _ in range(50):         # drained as clocked.py drains: one read at a time until [] (bounded)
            batch = rx.receive(0.0, max_reads=1)
            if not batch:
                break
            got += batch
        assert [(m.get_type(), m.time_boot_ms) for m in got] == [("ATTITUDE", k) for k in range(5)]  # type: ignore
        assert [m.time_usec for m in rx.take_deferred()] == list(range(5))
        assert rx.unread == 5
    finally:
        rx.close()
        tx.close()
