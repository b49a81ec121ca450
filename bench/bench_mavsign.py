"""Per-frame cost of MAVLink 2 signing on the agent's hot path: signed vs unsigned.

    .venv/bin/python bench/bench_mavsign.py [--frames 20000] [--repeat 3]

What one control tick does with its vehicle, through agent.runtime.vehicle.VehicleLink's own
code (no socket: the datagram is handed to the receive path and the setpoint's ``sendto`` is
replaced by a no-op, so only the codec work is timed):

* encode: ``send_accel`` (frame conversion, mavcodec's SET_POSITION_TARGET_LOCAL_NED, and,
  signed, a wall-clock timestamp + SHA-256 signature);
* decode: one LOCAL_POSITION_NED datagram from the locked vehicle address (split, CRC,
  source check, and, signed, the signature and replay check; then the decode).

Signed frames carry strictly increasing timestamps (made by pymavlink beforehand), as a live
vehicle's do, so every one takes the full verification path. Prints the median of
``--repeat`` runs of ``--frames`` frames each, in microseconds of this thread's CPU time per
frame (CPU time, not wall time: on a loaded machine wall time mostly measures the others).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime.vehicle import VehicleLink  # noqa: E402
from gscommon.mavsign import signing_timestamp  # noqa: E402

KEY = bytes(range(32))
ADDR = ("127.0.0.1", 14580)


def _frames(n: int, key: bytes | None) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        sg = mav.signing
        sg.secret_key, sg.sign_outgoing = key, True
        sg.timestamp = signing_timestamp(time.time_ns())
    return [bytes(mav.local_position_ned_encode(k, 1.0 + k * 1e-3, 2.0, -10.0, 0.1, 0.2,
                                                 0.0).pack(mav)) for k in range(n)]


def _link(key: bytes | None) -> VehicleLink:
    link = VehicleLink("udpin:127.0.0.1:14540", 1, key=key)  # never opened
    link._sock = object()  # type: ignore[assignment]  # send_accel only checks it is there
    link._peer = ADDR
    link._sendto = lambda buf: None  # type: ignore[method-assign]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = signing_timestamp(time.time_ns())
    hb = mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav)
    link._on_datagram(bytes(hb), ADDR)  # the link locks onto ADDR
    assert link.vehicle_address == ADDR
    return link


def _run(key: bytes | None, n: int) -> tuple[float, float]:
    link = _link(key)  # its heartbeat first: the frames must be newer in the same stream
    frames = _frames(n, key)
    accel = (0.5, -0.25, 1.0)
    t0 = time.thread_time()
    for k in range(n):
        link.send_accel(accel, k)
    t1 = time.thread_time()
    on_datagram = link._on_datagram
    for f in frames:
        on_datagram(f, ADDR)
    t2 = time.thread_time()
    assert link.state.rx_frames == n + 1, (link.state.rx_frames, dict(link.counters))
    return (t1 - t0) / n * 1e6, (t2 - t1) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    for name, key in (("unsigned", None), ("signed", KEY)):
        runs = [_run(key, args.frames) for _ in range(args.repeat)]
        enc = statistics.median(r[0] for r in runs)
        dec = statistics.median(r[1] for r in runs)
        print(f"{name:8s}  encode {enc:6.2f} us/frame  decode {dec:6.2f} us/frame  "
              f"per tick {enc + dec:6.2f} us  (median of {args.repeat} x {args.frames})")


if __name__ == "__main__":
    main()
