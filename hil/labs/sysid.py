"""Lab 2.3 — system identification of the motor: PWM % → speed °/s.

1. Data acquisition (2.3.1). The motor runs unregulated in brake mode (speed is then linear in PWM) at the
   operating point, 50 %, until it is steady; then a PRBS of ±20 % PWM drives it while the encoder is read every
   sample. The seed switches its PRBS at 0.5 Hz; here the default clock is 0.2 s: the motor's time constant is
   ~70 ms, so a 2 s hold spends 96 % of the record in steady state and says little about the dynamics, while a
   0.2 s clock (≈ 3τ) puts the PRBS's power up to ~2 Hz ≈ 1/(2πτ), around the motor's corner frequency, and
   still reaches steady state in most holds for the gain. ``--switch-period 2`` reproduces the seed.
2. Estimation (2.3.2). Deviations from the operating point, a 70/30 contiguous split, ``tfest(est, 2, 0)``, the
   fit on the validation block (``compare``, initial state estimated since the block starts mid-run) and the
   residual tests (``resid``).
3. Verification (2.3.3). A PWM pulse (50 → 70 → 50 %) goes to the brick and to the model side by side.

The operating point also gives the friction the linear model leaves out: in steady state y_op = K·(u_op − u_f),
so u_f = u_op − y_op/K is the PWM that Coulomb friction eats (model-pid uses it).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import control
import numpy as np

from hil.control import plots
from hil.control.sysid import compare, iddata, prbs, resid, simulate, tfest
from hil.labs.common import (
    FixedRate,
    LabError,
    choose_period_s,
    drive_unregulated,
    encoder_speed,
    measure_round_trip_s,
    open_brick,
    plant_info,
    print_table,
    read_motor,
    summary_head,
    write_csv,
    write_summary,
)

NAME = "sysid"
TITLE = "2.3 System identification (PWM % → speed °/s)"

DEFAULTS: dict[str, Any] = {
    "port": 1,
    "ts_s": 0.02,
    "settle_s": 1.0,
    "duration_s": 12.0,
    "offset_percent": 50.0,
    "amplitude_percent": 20.0,
    "switch_period_s": 0.2,
    "split": 0.7,
    "estimate_delay": False,
    "pulse_percent": 20.0,
    "pulse_s": 1.0,
    "link": None,
    "seed": None,
}


def _acquire(brick: Any, port: int, u: np.ndarray, loop: FixedRate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Send u[k] after reading the encoder at t_k; returns (t_s, angle_deg, u_sent)."""
    n = len(u)
    t = np.empty(n)
    angle = np.empty(n)
    sent = np.empty(n)
    for k in range(n):
        r = read_motor(brick, port)
        t[k] = r.t_s - loop.t0
        angle[k] = r.rotation_deg
        sent[k] = drive_unregulated(brick, port, u[k])
        loop.wait()
    return t, angle, sent


def model_dict(model: control.TransferFunction) -> dict[str, list[float]]:
    num = np.atleast_1d(np.squeeze(model.num[0][0])).astype(float)
    den = np.atleast_1d(np.squeeze(model.den[0][0])).astype(float)
    return {"num": num.tolist(), "den": den.tolist()}


def model_from_dict(d: dict[str, Any]) -> control.TransferFunction:
    sys = control.tf(d["num"], d["den"])
    sys.input_delay_s = float(d.get("input_delay_s", 0.0) or 0.0)  # type: ignore[attr-defined]
    return sys


def dominant_tau_s(model: control.TransferFunction) -> float:
    """1/|slowest pole| for a stable real dominant pole [s]."""
    poles = np.asarray(control.poles(model))
    slow = poles[np.argmin(np.abs(poles.real))]
    return float(-1.0 / slow.real) if slow.real < 0 else math.nan


def run(brick_url: str = "emu://", out_dir: Path | str = "out/sysid", **options: Any) -> dict[str, Any]:
    """Run the lab; writes ``summary.json``, ``sysid.csv``, ``verification.csv`` and four PNGs to ``out_dir``."""
    o = {**DEFAULTS, **{k: v for k, v in options.items() if v is not None}}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    port = int(o["port"])
    u_op = float(o["offset_percent"])
    notes: list[str] = []
    with open_brick(brick_url, link=o["link"], seed=o["seed"]) as brick:
        emulated = getattr(brick.transport, "brick", None) is not None
        rtt = measure_round_trip_s(brick, port)
        ts, note = choose_period_s(float(o["ts_s"]), rtt)
        if note:
            notes.append(note)
        n_settle = max(2, int(round(float(o["settle_s"]) / ts)))
        n_id = int(round(float(o["duration_s"]) / ts))
        switch = float(o["switch_period_s"])
        if switch < 4 * ts:
            # A PRBS clocked at the sample rate of a slow link is noise the motor cannot follow.
            notes.append(f"PRBS clock raised from {switch:g} s to {4 * ts:g} s (4 samples)")
            switch = 4 * ts
        excitation = prbs(n_id, ts, switch_period_s=switch, amplitude=float(o["amplitude_percent"]), offset=u_op,
                          kind="mls", rng=o["seed"] if o["seed"] is not None else 0)
        n_pulse = int(round(float(o["pulse_s"]) / ts))
        pulse = np.concatenate([np.full(n_pulse // 2, u_op), np.full(n_pulse, u_op + float(o["pulse_percent"])),
                                np.full(n_pulse, u_op)])
        u_all = np.concatenate([np.full(n_settle, u_op), excitation, np.full(n_settle, u_op), pulse])
        brick.reset_motor_position(port, False)
        loop = FixedRate(brick, ts)
        t, angle, sent = _acquire(brick, port, u_all, loop)
        battery_mv = float(brick.get_battery_level_mv())
        plant = plant_info(brick, port) if emulated else None
        brick.stop_motors()
        overruns = loop.overruns
    speed = encoder_speed(t, angle)
    write_csv(out / "sysid.csv", {"t_s": t, "pwm_percent": sent, "rotation_deg": angle, "speed_deg_per_s": speed})

    # Identification record: from the last settled sample before the PRBS to its end. y[k] is the mean speed
    # over (t_k−1, t_k] and u[k] is held from t_k: the iddata convention.
    i0 = n_settle - 1
    i1 = n_settle + n_id
    settle_window = slice(max(1, n_settle - max(3, int(0.3 / ts))), n_settle)
    y_op = float(np.mean(speed[settle_window]))
    if not y_op > 0:
        raise LabError(f"sysid: the motor on port {'ABC'[port]} did not turn at {u_op:g} % PWM (speed {y_op:.1f} °/s)")
    data = iddata(speed[i0:i1] - y_op, sent[i0:i1] - u_op, ts)
    est, val = data.split(float(o["split"]))
    model = tfest(est, 2, 0, input_delay_s=math.nan if o["estimate_delay"] else None)
    fit_val = compare(val, model, initial_condition="estimate")
    fit_est = compare(est, model)
    res = resid(val, model, max_lag=max(1, min(25, len(val) // 4)), initial_condition="estimate")
    num, den = model_dict(model)["num"], model_dict(model)["den"]
    dc_gain = float(num[-1] / den[-1])
    poles = np.asarray(control.poles(model))
    tau = dominant_tau_s(model)
    friction_pwm = u_op - y_op / dc_gain

    # Verification: the pulse to the brick and to the model, from the operating point.
    j0 = len(u_all) - len(pulse) - 1
    t_ver = t[j0:] - t[j0]
    y_ver = speed[j0:]
    y_model = y_op + simulate(model, sent[j0:] - u_op, ts)
    fit_ver = float(100.0 * (1 - np.linalg.norm(y_ver - y_model) / np.linalg.norm(y_ver - y_ver.mean())))
    write_csv(out / "verification.csv", {"t_s": t_ver, "pwm_percent": sent[j0:], "speed_measured_deg_per_s": y_ver,
                                         "speed_model_deg_per_s": y_model})
    y_val_hat = val.y - res.residuals
    figs = [
        plots.plot_time_series(out / "excitation.png", data.t, {"speed − y_op [°/s]": data.y},
                               ylabel="speed deviation [°/s]", twin={"PWM − u_op [%]": data.u},
                               twin_ylabel="PWM deviation [%]",
                               title=f"PRBS ±{o['amplitude_percent']:g} % around {u_op:g} %, clock {switch:g} s"),
        plots.plot_compare(out / "compare_validation.png", val.t, val.y, y_val_hat, fit_val,
                           ylabel="speed deviation [°/s]", title="Validation block (last 30 %)"),
        plots.plot_resid(out / "residuals.png", res, title="Residuals on the validation block"),
        plots.plot_time_series(out / "verification.png", t_ver, {"brick": y_ver, "model": y_model},
                               ylabel="speed [°/s]", twin={"PWM [%]": sent[j0:]}, twin_ylabel="PWM [%]",
                               title=f"Verification: pulse {u_op:g} → {u_op + o['pulse_percent']:g} % (fit "
                                     f"{fit_ver:.1f} %)"),
    ]
    md = model_dict(model)
    md["input_delay_s"] = float(getattr(model, "input_delay_s", 0.0) or 0.0)
    summary: dict[str, Any] = {
        **summary_head(NAME, brick_url, {k: o[k] for k in DEFAULTS}, emulated=emulated),
        "ts_s": ts,
        "round_trip_s": rtt,
        "model": md,
        "fit_validation_percent": fit_val,
        "fit_estimation_percent": fit_est,
        "fit_verification_percent": fit_ver,
        "poles": [[float(p.real), float(p.imag)] for p in poles],
        "dc_gain": dc_gain,
        "tau_s": tau,
        "operating_point": {"pwm_percent": u_op, "speed_deg_per_s": y_op},
        "friction_pwm_percent": friction_pwm,
        "battery_mv": battery_mv,
        "resid": {"whiteness_ok": res.whiteness_ok, "independence_ok": res.independence_ok,
                  "max_abs_crosscorr": float(np.max(np.abs(res.crosscorr))), "bound_99": res.bound_99},
        "samples": {"estimation": len(est), "validation": len(val)},
        "overruns": overruns,
        "notes": notes,
        "files": {"csv": ["sysid.csv", "verification.csv"], "figures": [f.name for f in figs]},
    }
    rows: list[tuple] = [
        ("sample time", ts * 1000, "ms"),
        ("DC gain", dc_gain, "°/s per %"),
        ("dominant time constant", tau * 1000, "ms"),
        ("poles", ", ".join(f"{p.real:.1f}" + (f"{p.imag:+.1f}j" if p.imag else "") for p in poles), "rad/s"),
        ("fit estimation / validation", f"{fit_est:.1f} / {fit_val:.1f}", "%"),
        ("fit verification pulse", fit_ver, "%"),
        ("friction PWM (u_op − y_op/K)", friction_pwm, "%"),
    ]
    if plant is not None:
        summary["plant"] = plant
        gain = plant["linearised"]["gain_deg_per_s_per_pwm"]
        tau_true = plant["linearised"]["tau_s"]
        summary["plant_check"] = {"dc_gain_error_percent": 100 * (dc_gain / gain - 1),
                                  "tau_error_percent": 100 * (tau / tau_true - 1)}
        rows += [("plant (emulator): gain", gain, "°/s per %"), ("plant (emulator): τ", tau_true * 1000, "ms")]
    write_summary(out, summary)
    print_table(TITLE, rows)
    return summary
