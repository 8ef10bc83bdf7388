"""Lab 2.4 — design a position PID on the identified model, predict, run, compare.

The speed model G(s) of lab 2.3 (PWM % → °/s) becomes the position plant G(s)/s.
:func:`hil.control.design.design_pid` designs a PID for stated specs (default: ≤ 25 % overshoot, 2 % settling in
1 s, at the loop's sample time), the discrete loop is predicted with :func:`hil.control.design.simulate_pid_loop`
(the same :class:`hil.control.pid.PID`, clamp and sample-and-hold as on the brick) and the controller then runs on
the brick over the wire. The Bode plot of
the loop C·G/s shows the margins.

The linear model leaves out the motor's Coulomb friction; lab 2.3 measured it as the PWM u_f the operating point
loses (u_op − y_op/K), and the controller adds it as dead-zone compensation (±u_f with the sign of its output) so
the brick behaves like the model. ``--no-friction-compensation`` shows what the friction does otherwise.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import control
import numpy as np

from hil.control import plots
from hil.control.design import design_pid, simulate_pid_loop, step_info
from hil.labs import sysid as sysid_lab
from hil.labs.common import (
    FixedRate,
    choose_period_s,
    drive_unregulated,
    measure_round_trip_s,
    open_brick,
    plant_info,
    print_table,
    read_motor,
    summary_head,
    write_csv,
    write_summary,
)

NAME = "model-pid"
TITLE = "2.4 PID designed on the identified model"

DEFAULTS: dict[str, Any] = {
    "port": 1,
    "ts_s": 0.01,
    "setpoint_deg": 60.0,
    "step_s": 2.0,
    "overshoot_percent": 25.0,
    "settling_time_s": 1.0,
    "structure": "PID",
    "friction_compensation": True,
    "model": None,  # {"num": [...], "den": [...]} of the speed model; None: run the sysid lab first
    "model_from": None,  # a sysid summary.json
    "friction_pwm_percent": None,
    "sysid_options": None,
    "link": None,
    "seed": None,
}


def _load_model(o: dict[str, Any], brick_url: str, out: Path) -> tuple[dict[str, Any], float, str]:
    """The speed model, the friction PWM and where they came from."""
    if o["model"] is not None:
        friction = float(o["friction_pwm_percent"] or 0.0)
        return dict(o["model"]), friction, "given"
    if o["model_from"] is not None:
        path = Path(o["model_from"])
        try:
            s = json.loads(path.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ValueError(f"model_from (--model-from) {path}: not a sysid summary.json (no JSON: {exc})") from None
        if not isinstance(s, dict) or not isinstance(s.get("model"), dict):
            raise ValueError(f"model_from (--model-from) {path}: not a sysid summary.json (it has no \"model\" "
                             f"entry; `nxt-hil lab sysid` writes one)")
        return s["model"], float(s.get("friction_pwm_percent", 0.0)), str(path)
    sopts = dict(o["sysid_options"] or {})
    sopts.setdefault("link", o["link"])
    sopts.setdefault("seed", o["seed"])
    sopts.setdefault("port", o["port"])
    s = sysid_lab.run(brick_url, out / "sysid", **sopts)
    return s["model"], float(s["friction_pwm_percent"]), "sysid lab (sysid/summary.json)"


def run(brick_url: str = "emu://", out_dir: Path | str = "out/model-pid", **options: Any) -> dict[str, Any]:
    """Run the lab; writes ``summary.json``, ``step.csv``, ``step.png`` and ``bode.png`` to ``out_dir``."""
    o = {**DEFAULTS, **{k: v for k, v in options.items() if v is not None}}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    port = int(o["port"])
    model_d, friction_pwm, model_source = _load_model(o, brick_url, out)
    speed_model = control.tf(model_d["num"], model_d["den"])
    plant = speed_model * control.tf([1.0], [1.0, 0.0])
    setpoint = float(o["setpoint_deg"])
    notes: list[str] = []
    with open_brick(brick_url, link=o["link"], seed=o["seed"]) as brick:
        emulated = getattr(brick.transport, "brick", None) is not None
        rtt = measure_round_trip_s(brick, port)
        ts, note = choose_period_s(float(o["ts_s"]), rtt)
        if note:
            notes.append(note)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            design = design_pid(plant, overshoot_percent=float(o["overshoot_percent"]),
                                settling_time_s=float(o["settling_time_s"]), ts_s=ts, structure=o["structure"])
        comp = friction_pwm if o["friction_compensation"] else 0.0
        comp = max(0.0, comp)
        # Prediction: the same discrete PID (clamp included) on the ZOH model; the link's one-way latency delays
        # the PWM (half the measured round trip).
        delay = 0.5 * rtt if brick.transport.link == "bluetooth" else 0.0
        t_pred, y_pred, u_pred = simulate_pid_loop(plant, design.to_pid(ts), setpoint, float(o["step_s"]),
                                                   delay_s=delay)
        pid = design.to_pid(ts, deadzone_compensation=comp)
        drive_unregulated(brick, port, 0)
        brick.clock.sleep(0.3)
        theta0 = float(read_motor(brick, port).rotation_deg)
        loop = FixedRate(brick, ts)
        n = len(t_pred)
        t, y, u = np.empty(n), np.empty(n), np.empty(n)
        for k in range(n):
            r = read_motor(brick, port)
            t[k] = r.t_s - loop.t0
            y[k] = r.rotation_deg - theta0
            u[k] = drive_unregulated(brick, port, pid.update(setpoint, y[k]))
            loop.wait()
        drive_unregulated(brick, port, 0)
        plant_truth = plant_info(brick, port) if emulated else None
        overruns = loop.overruns
    measured = step_info(t, y, setpoint, initial_value=0.0)
    predicted = step_info(t_pred, y_pred, setpoint, initial_value=0.0)
    write_csv(out / "step.csv", {"t_s": t, "position_measured_deg": y, "pwm_measured_percent": u,
                                 "t_predicted_s": t_pred, "position_predicted_deg": y_pred,
                                 "pwm_predicted_percent": u_pred})
    figs = [
        plots.plot_step_comparison(out / "step.png",
                                   {"predicted (model)": (t_pred, y_pred), "measured (brick)": (t, y)},
                                   setpoint=setpoint, ylabel="position [°]",
                                   title=f"{o['structure']} designed for ≤ {o['overshoot_percent']:g} % overshoot, "
                                         f"Ts ≤ {o['settling_time_s']:g} s"),
        plots.plot_bode(out / "bode.png", {"loop C·G/s": design.loop_tf}, title="Open loop with margins"),
    ]

    def step_d(s: Any) -> dict[str, float]:
        return {"overshoot_percent": s.overshoot_percent, "settling_time_s": s.settling_time_s,
                "rise_time_s": s.rise_time_s, "peak_time_s": s.peak_time_s, "steady_state_deg": s.steady_state,
                "steady_state_error_deg": s.steady_state_error}

    g = design.gains
    mg = design.margins
    summary: dict[str, Any] = {
        **summary_head(NAME, brick_url, {k: o[k] for k in DEFAULTS if k != "model"}, emulated=emulated),
        "ts_s": ts,
        "round_trip_s": rtt,
        "model": model_d,
        "model_source": model_source,
        "specs": {"overshoot_percent": float(o["overshoot_percent"]), "settling_time_s": float(o["settling_time_s"])},
        "gains": {"kp": g.kp, "ki": g.ki, "kd": g.kd, "ti_s": g.ti_s, "td_s": g.td_s},
        "friction_compensation_pwm_percent": comp,
        "margins": {"gain_margin_db": mg.gm_db, "phase_margin_deg": mg.pm_deg, "wcg_rad_per_s": mg.wcg_rad_per_s,
                    "wcp_rad_per_s": mg.wcp_rad_per_s},
        "design_meets_specs": design.meets_specs,
        "predicted_continuous": step_d(design.step),
        "predicted": step_d(predicted),
        "measured": step_d(measured),
        "overshoot_difference_percent": measured.overshoot_percent - predicted.overshoot_percent,
        "overruns": overruns,
        "notes": notes + list(design.notes),
        "files": {"csv": ["step.csv"], "figures": [f.name for f in figs]},
    }
    if plant_truth is not None:
        summary["plant"] = plant_truth
    write_summary(out, summary)

    def f(v: float, unit: str = "") -> str:
        return "—" if not math.isfinite(v) else f"{v:.3g}{unit}"

    print_table(TITLE, [
        ("gains Kp, Ki, Kd", f"{g.kp:.3g}, {g.ki:.3g}, {g.kd:.3g}", "%/°, %/(°·s), %·s/°"),
        ("friction compensation", comp, "% PWM"),
        ("gain / phase margin", f"{f(mg.gm_db, ' dB')} / {f(mg.pm_deg, '°')}", ""),
        ("overshoot predicted / measured", f"{predicted.overshoot_percent:.1f} / {measured.overshoot_percent:.1f}",
         "%"),
        ("settling predicted / measured", f"{f(predicted.settling_time_s)} / {f(measured.settling_time_s)}", "s"),
        ("steady-state error measured", measured.steady_state_error, "°"),
    ])
    return summary
