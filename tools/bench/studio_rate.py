"""How often the studio's scopes really refresh in a browser, against a bare Bokeh page measured in the same run.

Two pages are served, each by its own process, and watched in turn by the same headless Debian Chromium (Playwright):

- **studio**: what ``nxt-hil studio --brick emu://`` serves (``hil.studio.app.Studio``), motor A running;
- **baseline**: a bare Bokeh server page with the studio's two scope charts (same size, tools, shared time axis
  stepped by the server) streaming one sine each at the studio's period (``UPDATE_MS``) — what Bokeh and this
  browser can do at best on this machine, with no readouts, screen, widgets or brick.

In the page, for ``--seconds``, it counts each scope's real repaints (BokehJS ``PlotView.repainted``) that show new
data (the last time stamp of the chart's source changed since its previous paint): that is the rate a user sees,
issue 14 asks for ≥ 20 per scope.  Beside it: the Bokeh change events the page applied (``c:data`` streamed samples,
``u:text`` readouts), the animation frames, the websocket frames received, and the CPU each side spent — the
browser's renderer process per fresh frame, and the server's event-loop thread per update (its Bokeh serialisation
and websocket writes included) against the update's slot — so a result on a loaded machine says which side ran out.

Run: ``python tools/bench/studio_rate.py [--seconds 10] [--rounds 2]`` (needs the studio extra, playwright and
/usr/bin/chromium).  ``--serve studio|baseline READY STATS`` is the server side (started by the benchmark itself).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
TARGET = 20.0  # scope refreshes per second (issue 14)
COUNT_JS = """ms => new Promise(res => {
    const doc = window.Bokeh.documents[0], counts = {};
    const cb = ev => { const k = ev.constructor.name + ':' + (ev.attr || ''); counts[k] = (counts[k] || 0) + 1; };
    doc.on_change(cb);
    const scopes = [...window.Bokeh.index.all_views()].filter(
        v => v.repainted && /^scope/.test(v.model.name || (v.model.title && v.model.title.text) || ''));
    const fresh = scopes.map(() => 0), paints = scopes.map(() => 0), last = scopes.map(() => null);
    const slots = scopes.map((v, i) => () => {
        paints[i]++;
        const src = v.model.renderers.find(r => r.data_source && r.data_source.data.t_s).data_source;
        const t = src.data.t_s[src.data.t_s.length - 1];
        if (t !== last[i]) { fresh[i]++; last[i] = t; }
    });
    scopes.forEach((v, i) => v.repainted.connect(slots[i]));
    let frames = 0, done = false;
    const raf = () => { frames++; if (!done) requestAnimationFrame(raf); };
    requestAnimationFrame(raf);
    setTimeout(() => {
        done = true; doc.remove_on_change(cb); scopes.forEach((v, i) => v.repainted.disconnect(slots[i]));
        res({counts, fresh, paints, frames}); }, ms); })"""


# -- the server side (a child process) ---------------------------------------------------------------------------

class LoopStats:
    """CPU of each thread of this process between SIGUSR1 (start) and SIGUSR2 (stop: written to ``path``), and
    the number of page updates meanwhile."""

    def __init__(self, path: str) -> None:
        self.path, self.updates, self._start = path, 0, None
        signal.signal(signal.SIGUSR1, lambda *_: self.start())
        signal.signal(signal.SIGUSR2, lambda *_: self.stop())

    @staticmethod
    def thread_cpu() -> dict[str, float]:
        out: dict[str, float] = {}
        for t in threading.enumerate():
            try:
                with open(f"/proc/self/task/{t.native_id}/stat") as fh:
                    f = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            out[t.name] = out.get(t.name, 0.0) + (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
        return out

    def start(self) -> None:
        self._start = (time.monotonic(), self.updates, self.thread_cpu())

    def stop(self) -> None:
        t0, n0, cpu0 = self._start
        dt, cpu1 = time.monotonic() - t0, self.thread_cpu()
        with open(self.path + ".tmp", "w") as fh:
            json.dump({"seconds": dt, "updates": self.updates - n0,
                       "cpu_s": {k: v - cpu0.get(k, 0.0) for k, v in cpu1.items()}}, fh)
        os.replace(self.path + ".tmp", self.path)


def serve_studio(stats: LoopStats):
    from hil.studio import view
    from hil.studio.app import Studio

    update = view.StudioView.update

    def counted(self) -> None:
        stats.updates += 1
        update(self)

    view.StudioView.update = counted
    studio = Studio("emu://")  # as ``nxt-hil studio --brick emu://`` (the process ends with SIGTERM)
    return studio.page_url, studio


def serve_baseline(stats: LoopStats):
    """The studio's two charts and nothing else, streaming a sine sampled at 50 Hz (the studio's poll rate)."""
    from bokeh.models import ColumnDataSource, DataRange1d, Range1d
    from bokeh.plotting import figure

    from hil.studio.server import StudioServer
    from hil.studio.view import UPDATE_MS

    t_start = time.monotonic()

    def make(doc, *_args, **_kw):
        x_range = Range1d(0.0, 10.0, syncable=False)  # stepped by the server, as the studio's
        source = ColumnDataSource({"t_s": [], "y": []})
        sent = [0]
        for i in range(2):
            fig = figure(height=230, width=1100, x_range=x_range, y_range=DataRange1d(syncable=False),
                         min_border_left=70, tools="xpan,xwheel_zoom,box_zoom,reset,save",
                         x_axis_label="time [s]", name=f"scope {i + 1}")
            fig.axis.minor_tick_line_color = None
            fig.xaxis.ticker.desired_num_ticks = 5
            fig.yaxis.ticker.desired_num_ticks = 4
            fig.line("t_s", "y", source=source, line_width=2)
            doc.add_root(fig)

        def update() -> None:
            stats.updates += 1
            n = int((time.monotonic() - t_start) * 50)
            ts = [k / 50 for k in range(sent[0], n)]
            sent[0] = n
            source.stream({"t_s": ts, "y": [math.sin(t) for t in ts]}, rollover=int(12.5 * 50))
            if ts and ts[-1] >= x_range.end:
                x_range.update(start=math.floor(ts[-1]) + 1 - 10.0, end=math.floor(ts[-1]) + 1.0)

        doc.add_periodic_callback(update, UPDATE_MS)

    class NoBrick:  # the server's poller argument: only the CSV route reads it
        scope = None

    server = StudioServer(NoBrick(), None, make_view=make).start()
    return server.url, server


def serve(kind: str, ready: str, stats_path: str) -> int:
    stats = LoopStats(stats_path)
    url, _running = (serve_studio if kind == "studio" else serve_baseline)(stats)
    with open(ready + ".tmp", "w") as fh:
        json.dump({"url": url}, fh)
    os.replace(ready + ".tmp", ready)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    done.wait()
    os._exit(0)  # the emulator and the server are daemon threads: nothing to flush


# -- the browser side --------------------------------------------------------------------------------------------

def chromium_cpu_s() -> dict[str, float]:
    """CPU seconds of every Chromium process by kind (renderer, gpu-process, browser…)."""
    out: dict[str, float] = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/cmdline") as fh:
                cmd = fh.read().replace("\0", " ")
            if "chromium" not in cmd.split(" ", 1)[0]:
                continue
            with open(f"/proc/{pid}/stat") as fh:
                f = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        m = re.search(r"--type=([\w-]+)", cmd)
        kind = m.group(1) if m else "browser"
        out[kind] = out.get(kind, 0.0) + (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")
    return out


def measure(browser, kind: str, seconds: float) -> dict:
    tmp = tempfile.mkdtemp()
    ready, stats_path = os.path.join(tmp, "ready.json"), os.path.join(tmp, "stats.json")
    proc = subprocess.Popen([sys.executable, __file__, "--serve", kind, ready, stats_path])
    try:
        deadline = time.monotonic() + 90
        while not os.path.exists(ready):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise SystemExit(f"studio_rate: the {kind} server did not start")
            time.sleep(0.1)
        with open(ready) as fh:
            url = json.load(fh)["url"]
        page = browser.new_page(viewport={"width": 1480, "height": 1250})
        frames: list[float] = []
        page.on("websocket", lambda ws: ws.on("framereceived", lambda _payload: frames.append(time.monotonic())))
        page.goto(url)
        page.wait_for_selector("canvas", timeout=90_000)
        if kind == "studio":
            page.get_by_role("button", name="run", exact=True).first.click(timeout=90_000)
        time.sleep(2.0)
        load = os.getloadavg()[0]
        t0, cpu0 = time.monotonic(), chromium_cpu_s()
        proc.send_signal(signal.SIGUSR1)
        seen = page.evaluate(COUNT_JS, int(seconds * 1000))
        proc.send_signal(signal.SIGUSR2)
        cpu1, n_frames = chromium_cpu_s(), sum(1 for t in frames if t >= t0)
        page.close()
        deadline = time.monotonic() + 10
        while not os.path.exists(stats_path) and time.monotonic() < deadline:
            time.sleep(0.05)
        with open(stats_path) as fh:
            server = json.load(fh)
    finally:
        proc.terminate()
        proc.wait(10)
    return {"kind": kind, "load": load, "seen": seen, "ws_frames": n_frames, "server": server,
            "browser_cpu_s": {k: v - cpu0.get(k, 0.0) for k, v in cpu1.items()}}


def report(r: dict, seconds: float, update_ms: float) -> float:
    seen, server = r["seen"], r["server"]
    per_scope = [n / seconds for n in seen["fresh"]]
    rate = min(per_scope) if per_scope else 0.0
    loop_s = server["cpu_s"].get("nxt-studio-http", 0.0)
    updates = max(server["updates"], 1)
    renderer_s = r["browser_cpu_s"].get("renderer", 0.0)
    fresh_frames = max(max(seen["fresh"], default=0), 1)
    counts = ", ".join(f"{k} {n / seconds:.1f}/s" for k, n in sorted(seen["counts"].items()))
    print(f"  {r['kind']:8s} load {r['load']:.2f}: scopes refreshed with new data "
          f"{' / '.join(f'{x:.1f}' for x in per_scope)} /s (all repaints {' / '.join(str(p) for p in seen['paints'])},"
          f" {seen['frames'] / seconds:.0f} animation frames/s); page events {counts}; "
          f"{r['ws_frames'] / seconds:.0f} websocket frames/s")
    print(f"  {'':8s} server: {server['updates'] / server['seconds']:.1f} updates/s, event loop "
          f"{1e3 * loop_s / updates:.1f} ms CPU per update (slot {update_ms:.0f} ms), whole process "
          f"{100 * sum(server['cpu_s'].values()) / server['seconds']:.0f} % of a core; browser renderer "
          f"{1e3 * renderer_s / fresh_frames:.0f} ms CPU per fresh frame "
          f"({100 * renderer_s / seconds:.0f} % of a core)")
    return rate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2, help="baseline and studio, alternated, this many times")
    ap.add_argument("--serve", nargs=3, metavar=("KIND", "READY", "STATS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.serve:
        return serve(*args.serve)
    from playwright.sync_api import sync_playwright

    from hil.studio.view import UPDATE_MS

    best = {"baseline": 0.0, "studio": 0.0}
    print(f"studio_rate: {args.rounds} round(s) of {args.seconds:.0f} s; update period {UPDATE_MS} ms; "
          f"load average at start {os.getloadavg()[0]:.2f}")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=ARGS)
        try:
            for i in range(args.rounds):
                print(f"round {i + 1}:")
                for kind in ("baseline", "studio"):
                    rate = report(measure(browser, kind, args.seconds), args.seconds, UPDATE_MS)
                    best[kind] = max(best[kind], rate)
        finally:
            browser.close()
    ratio = best["studio"] / best["baseline"] if best["baseline"] else math.nan
    verdict = "PASS" if best["studio"] >= TARGET else "FAIL"
    print(f"best of {args.rounds}: studio {best['studio']:.1f} scope refreshes/s per scope, bare Bokeh page "
          f"{best['baseline']:.1f} ({ratio:.2f}x) — {verdict} (target ≥ {TARGET:.0f}); "
          f"load average now {os.getloadavg()[0]:.2f}")
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    raise SystemExit(main())
