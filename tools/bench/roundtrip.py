"""Round trip over the pty and over TCP: GetOutputState through the served emulator vs a raw echo of the same bytes.

Both peers run in a child process with one selector thread (``python -m emulator.serve --pty --tcp 127.0.0.1:0
--link none`` and ``tools/bench/_echo.py``), and both are driven by the same raw client: write the Bluetooth-framed
telegram, read until the whole reply frame is back.  The emulator's latency model is off (``--link none``): this is
the cost of the emulator itself.  A third column is the same request through the hil transport (``serial://`` /
``tcp://``), i.e. what a user's ``brick.get_output_state()`` pays on the wire.

The VM.  On a VM whose idle vCPUs halt, a round trip costs ~10 µs when the client and its peer share a CPU and
~100 µs when each wake-up has to bring a halted vCPU back (a pty adds the kernel's flush worker, which runs where
the scheduler puts it); which one a run gets can flip between runs.  Two measures keep that out of the ratio:

- keep-awake (default; ``--no-keep-awake`` to see the raw VM): one ``SCHED_IDLE`` spinner per CPU, so no vCPU
  halts; such a spinner runs only when its CPU has nothing else to do and is preempted at once.
- placements: every measurement is taken under each placement — ``free`` (the scheduler's) and ``cpu N`` (the
  client and every thread of the peer pinned to CPU N) — with echo, emulator and hil repeats interleaved, so both
  sides of a ratio meet the same moments.  Each row is the best (lowest-median) repeat of its placement, as
  timeit's best-of; the verdict compares the best echo with the best emulator over all placements (noise only
  ever adds time), and each row's own ratio is printed beside it.

Prints median / p99 per round trip and the ratio emulator / echo (target ≤ 2×).
Run: ``python tools/bench/roundtrip.py [--number N] [--repeat R] [--placements free,0,1]``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from functools import partial

from _links import EchoProcess, KeepAwake, RawStream, machine, pin, summary_us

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


def via_hil(transport, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        transport.request(REQUEST, 2.0)
        out.append(time.perf_counter() - t0)
    return out


def _run(clients: dict, kind: str, n: int) -> list[float]:
    connect, measure = clients[kind]
    peer = connect()
    try:
        return measure(peer, n)
    finally:
        peer.close()


def _median(run: list[float]) -> float:
    return sorted(run)[len(run) // 2]


def parse_placements(text: str) -> list[str]:
    cpus = sorted(os.sched_getaffinity(0))
    out = []
    for part in text.split(","):
        part = part.strip()
        if part == "free":
            out.append(part)
        elif part.isdigit() and int(part) in cpus:
            out.append(part)
        else:
            raise argparse.ArgumentTypeError(f"placement {part!r}: 'free' or one of the CPUs {cpus}")
    return out


def main(argv=None) -> int:
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(143))  # SIGTERM unwinds: children are stopped
    cpus = sorted(os.sched_getaffinity(0))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--number", type=int, default=2000, help="round trips per repeat")
    ap.add_argument("--repeat", type=int, default=5, help="repeats per placement")
    ap.add_argument("--placements", type=parse_placements, default=["free"] + [str(c) for c in cpus],
                    help="comma-separated: 'free' and/or CPU numbers (default: free and every CPU)")
    ap.add_argument("--no-keep-awake", dest="keep_awake", action="store_false",
                    help="no SCHED_IDLE spinners: measure with the vCPUs free to halt")
    args = ap.parse_args(argv)
    print(machine())
    print(f"keep-awake spinners: {'on' if args.keep_awake else 'off'}")
    print(f"{'link':<6}{'placement':<11}{'echo p50/p99 µs':>18}{'emulator p50/p99 µs':>22}{'hil p50/p99 µs':>18}"
          f"{'ratio p50':>11}")
    worst = 0.0
    all_cpus = set(cpus)
    served_args = ("--pty", "--tcp", "127.0.0.1:0", "--link", "none")
    with KeepAwake(args.keep_awake), EchoProcess() as echo, ServedProcess(*served_args) as served:
        peers = [echo.proc.pid, served.proc.pid]
        try:
            for link in ("pty", "tcp"):
                # one connection at a time (the served TCP endpoint serves one client, like a brick), opened
                # before and closed after each repeat, outside the timing
                clients = {
                    "echo": (partial(RawStream, link, echo.endpoints[link]), raw_echo),
                    "emulator": (partial(RawStream, link, served.endpoints[link]), raw_emulator),
                    "hil": (partial(open_transport, served.url(link)), via_hil),
                }
                run = partial(_run, clients)
                best: dict[str, list[float]] = {}
                for kind in clients:
                    run(kind, 200)  # warm-up
                for placement in args.placements:
                    pin([0, *peers], all_cpus if placement == "free" else {int(placement)})
                    runs: dict[str, list[list[float]]] = {k: [] for k in clients}
                    for _ in range(args.repeat):  # interleaved: the three meet the same moments of the VM
                        for kind in clients:
                            runs[kind].append(run(kind, args.number))
                    row = {k: min(v, key=_median) for k, v in runs.items()}
                    for k, r in row.items():
                        if k not in best or _median(r) < _median(best[k]):
                            best[k] = r
                    e, s, h = (summary_us(row[k]) for k in clients)
                    where = "free" if placement == "free" else f"cpu {placement}"
                    print(f"{link:<6}{where:<11}{e[0]:>9.1f}/{e[1]:<8.1f}{s[0]:>12.1f}/{s[1]:<9.1f}"
                          f"{h[0]:>9.1f}/{h[1]:<8.1f}{s[0] / e[0]:>11.2f}", flush=True)
                e, s, h = (summary_us(best[k]) for k in clients)
                worst = max(worst, s[0] / e[0])
                print(f"{link:<6}{'best':<11}{e[0]:>9.1f}/{e[1]:<8.1f}{s[0]:>12.1f}/{s[1]:<9.1f}"
                      f"{h[0]:>9.1f}/{h[1]:<8.1f}{s[0] / e[0]:>11.2f}", flush=True)
        finally:
            pin([0], all_cpus)
    print(f"worst best-p50 ratio {worst:.2f} (target ≤ 2.00): {'PASS' if worst <= 2.0 else 'FAIL'}")
    return 0 if worst <= 2.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
