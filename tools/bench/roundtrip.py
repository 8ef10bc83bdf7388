"""Round trip over the pty and over TCP: GetOutputState through the served emulator vs a raw echo of the same bytes.

Both peers run in a child process with one selector thread (``python -m emulator.serve --pty --tcp 127.0.0.1:0
--link none`` and ``tools/bench/_echo.py``), and both are driven by the same raw client: write the Bluetooth-framed
telegram, read until the whole reply frame is back.  The emulator's latency model is off (``--link none``): this is
the cost of the emulator itself.  A third column is the same request through the hil transport (``serial://`` /
``tcp://``), i.e. what a user's ``brick.get_output_state()`` pays on the wire.

Prints median / p99 per round trip and the ratio emulator / echo (target ≤ 2×).
Run: ``python tools/bench/roundtrip.py [--number N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import time

from _links import EchoProcess, RawStream, machine, summary_us

from emulator.serve import ServedProcess
from hil.transports import open_transport
from nxt_proto import codec
from nxt_proto.framing import BluetoothDecoder, bt_frame

REQUEST = codec.GetOutputState(port=0).encode()
FRAME = bt_frame(REQUEST)


def raw_echo(stream: RawStream, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        stream.write(FRAME)
        stream.read_exactly(len(FRAME))
        out.append(time.perf_counter() - t0)
    return out


def raw_emulator(stream: RawStream, n: int) -> list[float]:
    dec = BluetoothDecoder()
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        stream.write(FRAME)
        reply = stream.read_frame(dec)
        out.append(time.perf_counter() - t0)
    assert codec.decode_reply(reply, "GetOutputState").port == 0
    return out


def via_hil(url: str, n: int) -> list[float]:
    t = open_transport(url)
    out = []
    try:
        for _ in range(n):
            t0 = time.perf_counter()
            t.request(REQUEST, 2.0)
            out.append(time.perf_counter() - t0)
    finally:
        t.close()
    return out


def best(repeat: int, fn, *args) -> list[float]:
    """The repeat whose median is lowest (as timeit's best-of: the least disturbed run)."""
    runs = [fn(*args) for _ in range(repeat)]
    return min(runs, key=lambda r: sorted(r)[len(r) // 2])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--number", type=int, default=2000, help="round trips per repeat")
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    print(machine())
    print(f"{'link':<6}{'echo p50/p99 µs':>18}{'emulator p50/p99 µs':>22}{'hil p50/p99 µs':>18}"
          f"{'ratio p50':>11}{'ratio p99':>11}")
    worst = 0.0
    with EchoProcess() as echo, ServedProcess("--pty", "--tcp", "127.0.0.1:0", "--link", "none") as served:
        for link in ("pty", "tcp"):
            e_stream = RawStream(link, echo.endpoints[link])
            s_stream = RawStream(link, served.endpoints[link])
            try:
                raw_echo(e_stream, 200)
                raw_emulator(s_stream, 200)  # warm-up
                e = summary_us(best(args.repeat, raw_echo, e_stream, args.number))
                s = summary_us(best(args.repeat, raw_emulator, s_stream, args.number))
            finally:
                e_stream.close()
                s_stream.close()
            h = summary_us(best(args.repeat, via_hil, served.url(link), args.number))
            worst = max(worst, s[0] / e[0])
            print(f"{link:<6}{e[0]:>9.1f}/{e[1]:<8.1f}{s[0]:>12.1f}/{s[1]:<9.1f}{h[0]:>9.1f}/{h[1]:<8.1f}"
                  f"{s[0] / e[0]:>11.2f}{s[1] / e[1]:>11.2f}")
    print(f"worst p50 ratio {worst:.2f} (target ≤ 2.00): {'PASS' if worst <= 2.0 else 'FAIL'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
