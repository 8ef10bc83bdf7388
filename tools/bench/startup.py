"""Start-up: ``nxt-hil info --brick emu://`` and ``nxt-hil lab nxtway --duration 1`` against
``python -c "import numpy, scipy.linalg"``, measured in the same run (issue 13 item 4; target: each ≤ 2×).

Each command is a fresh interpreter started exactly as the ``nxt-hil`` console script starts (``from hil.cli import
main``), so the figure is what a user waits for: imports, the command's work (one second of virtual time for the
lab, then its figure) and interpreter exit; ``lab nxtway --help`` (the lab's module and flags loaded, nothing run)
is printed beside them to split start-up from the lab's own work, and ``matplotlib`` (its import alone: the floor
of any command that draws a figure).  The children run with compiled-module caches (.pyc) as a user's Python writes
them, even where the environment sets PYTHONDONTWRITEBYTECODE.  The runs are interleaved — baseline, info, lab,
…, baseline, … — so a load change on a shared machine hits every command alike; each command's figure is the best of
``--repeat`` runs (the least disturbed one), the median is printed beside it.

``--imports`` also lists, per command, which of the heavy modules (python-control, scipy.signal, scipy.stats,
scipy.optimize, matplotlib) its process had loaded when it exited, and the slowest top-level imports of one run
(``python -X importtime``).

Run: ``python tools/bench/startup.py [--repeat 7] [--imports]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TARGET = 2.0

#: what the console script does (pip writes exactly this import into bin/nxt-hil)
_CLI = "import sys; from hil.cli import main; sys.exit(main())"

#: reported by --imports: the modules issue 13 says a light command must not load
HEAVY = ("control", "scipy.signal", "scipy.stats", "scipy.optimize", "matplotlib", "matplotlib.pyplot")

#: appended to a command with --imports: print which heavy modules are loaded at exit
_REPORT = ("import atexit, sys; atexit.register(lambda: print('HEAVY', sorted(m for m in {heavy!r} "
           "if m in sys.modules), file=sys.stderr)); ")


def commands(out_dir: str) -> dict[str, list[str]]:
    return {
        "baseline": [sys.executable, "-c", "import numpy, scipy.linalg"],
        "info": [sys.executable, "-c", _CLI, "info", "--brick", "emu://"],
        "lab nxtway": [sys.executable, "-c", _CLI, "lab", "nxtway", "--duration", "1", "--out", out_dir],
        # start-up alone: the lab's module and flags loaded, nothing run (no target; it splits the lab's figure)
        "nxtway --help": [sys.executable, "-c", _CLI, "lab", "nxtway", "--help"],
        # what matplotlib's import costs by itself (no target): the floor of any command that draws a figure
        "matplotlib": [sys.executable, "-c", "import matplotlib.figure, matplotlib.backends.backend_agg"],
    }

#: the commands issue 13 sets the 2x target for (the others are printed for the breakdown)
TARGETED = ("info", "lab nxtway")


#: a user's Python caches compiled modules (.pyc); a host that sets PYTHONDONTWRITEBYTECODE (this project's CI
#: machines do) makes every run compile all of the project's modules from source again (~0.6 s here), which is not
#: what a user waits for: the children run without it, and the warm-up writes the caches
_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def _run(argv: list[str]) -> float:
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=300, env=_ENV)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"startup bench: {' '.join(argv[2:]) or argv} failed ({done.returncode}):\n{done.stderr}")
    return elapsed


def _heavy(argv: list[str]) -> list[str]:
    code = _REPORT.format(heavy=HEAVY) + argv[2]
    done = subprocess.run([argv[0], "-c", code, *argv[3:]], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env=_ENV)
    line = next((x for x in done.stderr.splitlines() if x.startswith("HEAVY ")), "HEAVY ?")
    return line.removeprefix("HEAVY ")


def _slowest_imports(argv: list[str], n: int = 6) -> list[tuple[float, str]]:
    done = subprocess.run([argv[0], "-X", "importtime", *argv[1:]], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env=_ENV)
    top: list[tuple[float, str]] = []
    for line in done.stderr.splitlines():
        if line.startswith("import time:") and "|" in line and not line.endswith("package"):
            _self_us, cumulative_us, name = line.removeprefix("import time:").split("|")
            if cumulative_us.strip().isdigit() and not name.startswith("  "):  # top-level imports only
                top.append((int(cumulative_us) / 1e6, name.strip()))
    return sorted(top, reverse=True)[:n]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                 allow_abbrev=False)
    ap.add_argument("--repeat", type=int, default=7, help="runs of each command (interleaved); best-of is reported")
    ap.add_argument("--imports", action="store_true", help="also list heavy modules loaded and the slowest imports")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be ≥ 1, got {args.repeat}")
    with tempfile.TemporaryDirectory(prefix="nxt-hil-startup-") as out_dir:
        cmds = commands(out_dir)
        times: dict[str, list[float]] = {name: [] for name in cmds}
        for cmd in cmds.values():  # one warm-up each: the first run after an edit compiles .pyc files
            _run(cmd)
        for _ in range(args.repeat):
            for name, cmd in cmds.items():
                times[name].append(_run(cmd))
        base = min(times["baseline"])
        load = "{:.1f} {:.1f} {:.1f}".format(*os.getloadavg())
        print(f"start-up, best of {args.repeat} interleaved runs ({platform.python_implementation()} "
              f"{platform.python_version()}, {os.cpu_count()} CPUs, load average {load}; .pyc cached)")
        print(f"{'command':<14} {'best s':>8} {'median s':>9} {'× baseline':>11}")
        failed = False
        for name, values in times.items():
            ratio = min(values) / base
            verdict = "" if name not in TARGETED else ("  PASS" if ratio <= TARGET else "  FAIL")
            failed |= verdict == "  FAIL"
            print(f"{name:<14} {min(values):8.3f} {statistics.median(values):9.3f} {ratio:10.2f}×{verdict}")
        print(f"target: each ≤ {TARGET:g}× `python -c \"import numpy, scipy.linalg\"`")
        if args.imports:
            for name, cmd in cmds.items():
                print(f"\n{name}: heavy modules loaded: {_heavy(cmd)}")
                for seconds, module in _slowest_imports(cmd):
                    print(f"  {seconds:6.3f} s  {module}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
