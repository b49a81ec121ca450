"""One MAVLink-over-UDP link of one vehicle (adapter: sockets and framing, no decisions).

Each link owns a UDP socket bound to its local port, a pymavlink ``MAVLink`` object of the
generated v2 ``common`` dialect (own sequence numbers, own parser, own signing state) and a
peer address. Like PX4 SITL it starts by sending to the configured remote port and *learns*
the peer from the source address of the first valid packet; it re-learns from a new source
only when the current peer has been silent for ``PEER_TIMEOUT_S`` (so a restarted client on
a new ephemeral port is picked up, while two clients cannot steal the link from each other).

Every datagram is parsed on its own: a frame cut at the end of a datagram is counted as
``rx_truncated`` and discarded (UDP keeps MAVLink frames whole; gluing datagrams would let
one bad datagram corrupt the next). Nothing that arrives can raise out of :meth:`receive`.

Signing (a key given): outgoing frames are signed; an incoming frame is used only if its
signature verifies and its timestamp is newer than its stream's (gscommon/mavsign.py,
which replaces pymavlink's ``check_signature``: that one records a frame's timestamp before
checking its signature, so one forged frame with a far-future timestamp locks the real
sender out), except HEARTBEAT and RADIO_STATUS, which PX4 also accepts unsigned. Rejected
frames are counted ``rx_unsigned``, ``rx_bad_signature`` or ``rx_replay``. The peer is
learned only from a frame that verified: an unsigned heartbeat cannot redirect telemetry.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from gscommon.mavsign import Verdict, Verifier, signing_timestamp  # noqa: E402
from sim_plant.errors import PortInUseError  # noqa: E402

__all__ = ["PEER_TIMEOUT_S", "Link", "mavlink"]

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 3.0
_MAX_DATAGRAMS_PER_READ = 64
# Unsigned messages a signing vehicle still accepts (harmless link keep-alives).
_UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


_REJECTED = {Verdict.UNSIGNED: "rx_unsigned", Verdict.BAD_SIGNATURE: "rx_bad_signature",
             Verdict.REPLAY: "rx_replay"}


class _SigningMAVLink(mavlink.MAVLink):
    """pymavlink's codec with the signature checked before the stream's timestamp is
    recorded (gscommon.mavsign.Verifier); ``verdict`` keeps the last check's outcome for
    the counters."""

    def __init__(self, *args: Any, key: bytes, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.verifier = Verifier(key, lambda: signing_timestamp(time.time_ns()))
        self.verdict: Verdict | None = None

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803 - pymavlink's names
        v = self.verifier.check(msgbuf, srcSystem, srcComponent)
        if v is not Verdict.OK:
            self.verdict = v
            return False
        ts = int.from_bytes(msgbuf[-12:-6], "little")
        self.signing.timestamp = max(self.signing.timestamp, ts)  # as pymavlink does
        return True

    def send(self, mavmsg: Any, force_mavlink1: bool = False) -> None:
        # pymavlink adds 1 (10 us) per frame sent: ~1.6 ms per second at our rates, so an
        # hour without a peer would leave the stream an hour behind and a new receiver would
        # take it for a replay; the wall clock keeps it current
        sg = self.signing
        sg.timestamp = max(sg.timestamp, signing_timestamp(time.time_ns()))
        super().send(mavmsg, force_mavlink1=force_mavlink1)


def _bad_data_counter(reason: str) -> str:
    r = reason.lower()
    if "signature" in r:
        return "rx_bad_signature"
    if "crc" in r:
        return "rx_bad_crc"
    if "prefix" in r:
        return "rx_bad_prefix"
    return "rx_bad_frame"


class Link:
    """UDP socket + pymavlink codec for one (vehicle, link kind)."""

    def __init__(self, kind: str, vehicle_id: int, host: str, local_port: int,
                 remote_port: int, counters: Counter[str],
                 signing_key: bytes | None = None) -> None:
        self.kind = kind
        self.vehicle_id = vehicle_id
        self.sysid = vehicle_id
        self.counters = counters
        self.local = (host, local_port)
        self.peer: tuple[str, int] = (host, remote_port)
        self.peer_learned = False
        self._peer_last_rx_s = -1e9
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(self.local)
        except OSError as exc:
            self.sock.close()
            reason = "address already in use" if exc.errno == errno.EADDRINUSE else str(exc)
            raise PortInUseError(host, local_port, vehicle_id, kind, reason) from None
        self.sock.setblocking(False)
        self.signing = signing_key is not None
        if signing_key is None:
            self.mav = mavlink.MAVLink(self, srcSystem=vehicle_id, srcComponent=1)
        else:
            self.mav = _SigningMAVLink(self, srcSystem=vehicle_id, srcComponent=1,
                                       key=signing_key)
            sg = self.mav.signing
            sg.secret_key = signing_key
            sg.sign_outgoing = True
            sg.link_id = 0 if kind == "offboard" else 1
            # Wall-clock time seeds the signing timestamp (a protocol requirement: peers
            # reject a new stream whose timestamp is far behind theirs); a restarted plant
            # thereby starts above everything its predecessor sent.
            sg.timestamp = signing_timestamp(time.time_ns())
            sg.allow_unsigned_callback = self._allow_unsigned
        self.mav.robust_parsing = True

    def _allow_unsigned(self, mav: Any, msg_id: int) -> bool:
        """pymavlink asks this for every frame that is unsigned or failed the check."""
        verdict, mav.verdict = mav.verdict, None
        if msg_id in _UNSIGNED_OK:
            return True
        self.counters[_REJECTED[verdict or Verdict.UNSIGNED]] += 1
        return False

    # pymavlink calls this with every packed frame
    def write(self, buf: bytes) -> None:
        try:
            self.sock.sendto(buf, self.peer)
            self.counters["tx_packets"] += 1
        except OSError:
            # e.g. ECONNREFUSED from an earlier ICMP, ENOBUFS: telemetry is best effort
            self.counters["tx_errors"] += 1

    def send(self, msg: Any) -> None:
        self.mav.send(msg)

    def receive(self, t_s: float, handle: Callable[[Any, Link], None]) -> None:
        """Read every pending datagram and pass each valid message to ``handle(msg, link)``."""
        for _ in range(_MAX_DATAGRAMS_PER_READ):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.counters["rx_socket_errors"] += 1
                return
            self.counters["rx_datagrams"] += 1
            for msg in self._parse(data):
                if not self.signing or msg.get_signed():
                    self._learn_peer(addr, t_s)
                try:
                    handle(msg, self)
                except Exception:  # noqa: BLE001 - network input must never kill the plant
                    self.counters["rx_handler_errors"] += 1
                    log.exception("vehicle %d %s: handling %s failed", self.vehicle_id,
                                  self.kind, msg.get_type())

    def _parse(self, data: bytes) -> list[Any]:
        mav = self.mav
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink may raise anything on garbage
            self.counters["rx_parser_errors"] += 1
            msgs = []
        if mav.buf_len() > 0:
            self.counters["rx_truncated"] += 1
        self._reset_parser()
        out = []
        for m in msgs:
            typ = m.get_type()
            if typ == "BAD_DATA":
                reason = str(getattr(m, "reason", ""))
                if reason != "Invalid signature":  # counted by _allow_unsigned
                    self.counters[_bad_data_counter(reason)] += 1
            elif typ.startswith("UNKNOWN_"):
                self.counters["rx_unknown_msgid"] += 1
            else:
                self.counters["rx_messages"] += 1
                out.append(m)
        return out

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _learn_peer(self, addr: tuple[str, int], t_s: float) -> None:
        if addr == self.peer:
            self.peer_learned = True
            self._peer_last_rx_s = t_s
            return
        if not self.peer_learned or t_s - self._peer_last_rx_s > PEER_TIMEOUT_S:
            log.info("vehicle %d %s link: peer %s:%d", self.vehicle_id, self.kind, *addr)
            self.peer = addr
            self.peer_learned = True
            self._peer_last_rx_s = t_s
            self.counters["peer_changes"] += 1

    def close(self) -> None:
        self.sock.close()
