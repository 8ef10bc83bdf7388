"""``nxt-hil`` — the command line.

Every subcommand takes ``--brick URL`` (default ``emu://``, or ``$NXT_BRICK``).  Subcommands live in a registry;
``register_command(name, add_arguments, run)`` adds one.  Command modules outside this file — the project's own in
:data:`COMMAND_MODULES` (``hil.labs.cli``: ``lab``/``demo``), other packages' under the entry-point group
:data:`ENTRY_POINT_GROUP` — define ``register(register_command)`` and import :mod:`hil.cliapi`, never this module, so
the CLI depends on its commands and not the other way round (pytest's plugin hooks work the same way).

Exit codes: 0 success; 1 the brick or link failed (a status error, a time-out, a replay that differs);
2 bad input (the message names what was wrong; never a traceback); 130 interrupted.  Errors are one line on stderr,
``nxt-hil: COMMAND: what was wrong``.

Start-up stays fast: only the chosen command's arguments are declared (a lab's flags import that lab), and each
command imports what it needs when it runs, so ``decode``, ``info`` and ``--help`` never load scipy or matplotlib.
"""

from __future__ import annotations

import argparse
import gc
import importlib
import json
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from .cliapi import CliError, Command, StrictParser, check_brick_url

__all__ = ["main", "register_command", "CliError", "Command", "check_brick_url", "COMMAND_MODULES",
           "ENTRY_POINT_GROUP"]

DEFAULT_BRICK = "emu://"

#: The project's command modules (each defines ``register(register_command)``), imported when the parser is built.
COMMAND_MODULES: tuple[str, ...] = ("hil.labs.cli", "hil.run", "hil.studio.cli")

#: Other distributions add commands as ``[project.entry-points."nxt_hil.commands"] NAME = "pkg.module"`` (NAME: the
#: command it adds; the module defines ``register``).  They are looked up only when the command typed is not known
#: otherwise, or for the command list: reading installed metadata costs more than the rest of start-up.
ENTRY_POINT_GROUP = "nxt_hil.commands"

_REGISTRY: dict[str, Command] = {}


def register_command(name: str, add_arguments: Callable[[argparse.ArgumentParser], None],
                     run: Callable[[argparse.Namespace], int | None], help: str = "",
                     passthrough: bool = False) -> None:
    """Add (or replace) the subcommand ``name``: ``add_arguments(parser)`` declares its options (``--brick`` is
    added for it), ``run(args)`` does the work and returns an exit code (None = 0).  ``passthrough=True`` hands
    every argument after the name to ``run`` as ``args.argv`` unparsed."""
    _REGISTRY[name] = Command(name, add_arguments, run, help, passthrough)


# -- helpers -------------------------------------------------------------------------------------------------------

_check_url = check_brick_url


def _transport(args: argparse.Namespace):
    from .transports import open_transport

    _check_url(args.brick)
    return open_transport(args.brick)


def _open(args: argparse.Namespace):
    from .brick import Brick

    return Brick(_transport(args))


def _parse_hex(text: str) -> bytes:
    cleaned = text.strip().lower().replace(":", "").replace(" ", "").replace("_", "")
    if cleaned.startswith("0x"):
        cleaned = cleaned[2:]
    try:
        return bytes.fromhex(cleaned)
    except ValueError:
        raise CliError(f"{text!r} is not a hexadecimal telegram (expected pairs of hex digits, e.g. 000d)") from None


def _positive(kind: type, name: str) -> Callable[[str], Any]:
    def conv(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a {kind.__name__}, got {text!r}") from None
        if value <= 0:
            raise argparse.ArgumentTypeError(f"{name} must be > 0, got {text!r}")
        return value

    return conv


def _out(text: str = "") -> None:
    print(text, file=sys.stdout)


# -- decode ----------------------------------------------------------------------------------------------------------

def _decode_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("telegrams", nargs="+", metavar="HEX", help="telegram bytes in hex, e.g. 0004004b0100002068010000")
    p.add_argument("--bt", action="store_true", help="each telegram starts with the 2-byte Bluetooth length prefix")


def _decode(args: argparse.Namespace) -> int:
    from nxt_proto import describe

    for text in args.telegrams:
        data = _parse_hex(text)
        if args.bt:
            if len(data) < 2 or int.from_bytes(data[:2], "little") != len(data) - 2:
                raise CliError(f"{text!r}: the Bluetooth length prefix does not match the {len(data) - 2} bytes "
                               f"after it")
            data = data[2:]
        _out(f"{data.hex()}  {describe(data)}")
    return 0


# -- emulate ----------------------------------------------------------------------------------------------------------

def _emulate_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("argv", nargs="*", help="arguments for the emulator server (`nxt-hil emulate --help`)")


def _emulate(args: argparse.Namespace) -> int | None:
    try:
        serve = importlib.import_module("emulator.serve")
    except ModuleNotFoundError as exc:
        if exc.name not in ("emulator", "emulator.serve"):
            raise
        raise CliError("the emulator server (emulator.serve) is not available in this installation") from None
    return serve.main(list(args.argv))


# -- info / diag ------------------------------------------------------------------------------------------------

def _info(args: argparse.Namespace) -> int:
    with _open(args) as b:
        info = b.device_info()
        sleep_ms = b.keep_alive()
    _out(f"brick:      {info.name} ({args.brick})")
    _out(f"bluetooth:  {info.bt_address}")
    _out(f"firmware:   {info.firmware}")
    _out(f"battery:    {info.battery_mv} mV")
    _out(f"free flash: {info.free_flash_bytes} bytes")
    _out(f"sleep:      {'never' if sleep_ms == 0 else f'after {sleep_ms / 60000:g} min'}")
    return 0


def _diag_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("-n", "--count", type=_positive(int, "--count"), default=50, help="requests per probe")


def _diag(args: argparse.Namespace) -> int:
    from .diagnostics import diagnose

    with _open(args) as b:
        for report in diagnose(b, args.count):
            _out(str(report))
    return 0


# -- files ----------------------------------------------------------------------------------------------------------

def _files_args(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="files_cmd", metavar="ls|get|put|rm")
    sub.required = True
    ls = sub.add_parser("ls", help="list files")
    ls.add_argument("pattern", nargs="?", default="*.*")
    get = sub.add_parser("get", help="download a file")
    get.add_argument("name")
    get.add_argument("-o", "--out", help="local path (default: the name; '-' = stdout)")
    get.add_argument("-f", "--force", action="store_true", help="replace an existing local file")
    put = sub.add_parser("put", help="upload a file")
    put.add_argument("path")
    put.add_argument("--name", help="name on the brick (default: the file's base name)")
    put.add_argument("-f", "--force", action="store_true", help="replace an existing file")
    rm = sub.add_parser("rm", help="delete a file")
    rm.add_argument("name")
    for q in (ls, get, put, rm):
        q.add_argument("--brick", default=argparse.SUPPRESS, help="brick URL")


def _files(args: argparse.Namespace) -> int:
    from .files import progress_bar

    with _open(args) as b:
        if args.files_cmd == "ls":
            listing = b.list_files(args.pattern)
            for f in listing:
                _out(f"{f.size_bytes:>8}  {f.name}")
            _out(f"{len(listing)} file(s)")
        elif args.files_cmd == "get":
            dest = args.out or args.name
            if dest != "-" and os.path.exists(dest) and not args.force:
                # checked before the download: nothing is read from the brick only to be thrown away
                raise CliError(f"local file {dest!r} exists; pass --force to replace it (or -o PATH)")
            data = b.download(args.name, progress_bar(f"get {args.name}"))
            if dest == "-":
                sys.stdout.buffer.write(data)
            else:
                with open(dest, "wb") as fh:
                    fh.write(data)
        elif args.files_cmd == "put":
            if not os.path.isfile(args.path):
                raise CliError(f"no such local file {args.path!r}")
            name = args.name or os.path.basename(args.path)
            b.upload(args.path, name, progress_bar(f"put {name}"), overwrite=args.force)
        else:
            b.delete(args.name)
    return 0


# -- motor / sensor -------------------------------------------------------------------------------------------------

def _motor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="A, B or C")
    p.add_argument("--power", type=int, required=True, help="percent, -100..100")
    p.add_argument("--degrees", type=int, help="turn by this many degrees (firmware tacho limit) and stop")
    p.add_argument("--seconds", type=float, default=1.0, help="without --degrees: run this long, then stop")
    p.add_argument("--regulated", action="store_true", help="use the firmware's speed regulation")


def _motor(args: argparse.Namespace) -> int:
    from .brick import port_number
    from .motor import Motor

    port_number(args.port, output=True)
    if not -100 <= args.power <= 100:
        raise CliError(f"--power {args.power} is out of range; allowed: -100..100 percent")
    with _open(args) as b:
        m = Motor(b, args.port)
        start = m.rotation_count_deg()
        if args.degrees is not None:
            m.turn(args.power, args.degrees, brake=True, regulated=args.regulated)
        else:
            m.run(args.power, regulated=args.regulated)
            b.sleep(args.seconds)
            m.brake()
        b.sleep(0.1)
        moved = m.rotation_count_deg() - start
    _out(f"motor {m.name}: moved {moved}°")
    return 0


_SENSOR_TYPES = ("touch", "light", "light-ambient", "sound", "sound-dba", "ultrasonic", "gyro", "angle")


def _sensor_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="S1..S4 or 0..3")
    p.add_argument("--type", required=True, choices=_SENSOR_TYPES, dest="sensor_type")
    p.add_argument("--watch", action="store_true", help="keep reading")
    p.add_argument("--period", type=_positive(float, "--period"), default=0.1, help="seconds between readings")
    p.add_argument("--count", type=_positive(int, "--count"), help="readings with --watch (default: until Ctrl-C)")


def _make_sensor(b, kind: str, port: str):
    from . import sensors as s

    if kind == "touch":
        t = s.TouchSensor(b, port)
        return t, lambda: f"pressed={t.is_pressed()}"
    if kind in ("light", "light-ambient"):
        li = s.LightSensor(b, port, active=kind == "light")
        return li, lambda: f"light={li.intensity_pct()}%"
    if kind in ("sound", "sound-dba"):
        so = s.SoundSensor(b, port, dba=kind == "sound-dba")
        return so, lambda: f"sound={so.level_pct()}%"
    if kind == "ultrasonic":
        u = s.UltrasonicSensor(b, port)
        return u, lambda: f"distance={u.distance_cm()} cm"
    if kind == "gyro":
        g = s.HiTechnicGyro(b, port)
        return g, lambda: f"rate={g.rate_deg_per_s():.1f} deg/s (offset {g.offset:.1f})"
    a = s.AngleSensor(b, port)
    return a, lambda: f"angle={a.angle_deg():.1f} deg ({a.steps()} steps)"


def _sensor(args: argparse.Namespace) -> int:
    from .brick import port_number

    port_number(args.port, output=False)
    with _open(args) as b:
        sensor, read = _make_sensor(b, args.sensor_type, args.port)
        if args.sensor_type == "gyro":
            sensor.calibrate()
        n = 0
        while True:
            _out(f"t={b.clock.monotonic():.3f}s {read()}")
            n += 1
            if not args.watch or (args.count is not None and n >= args.count):
                break
            b.sleep(args.period)
    return 0


# -- trace ------------------------------------------------------------------------------------------------------------

class RecordingTransport:
    """Wraps a transport and records every telegram as ``{"t_ms", "dir": "tx"|"rx", "hex"}``."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.records: list[dict[str, Any]] = []
        self._t0 = inner.clock.monotonic()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def _log(self, direction: str, data: bytes) -> None:
        t_ms = round((self.inner.clock.monotonic() - self._t0) * 1e3, 3)
        self.records.append({"t_ms": t_ms, "dir": direction, "hex": bytes(data).hex()})

    def request(self, telegram: bytes, timeout_s: float = 1.0) -> bytes:
        self._log("tx", telegram)
        reply = self.inner.request(telegram, timeout_s=timeout_s)
        self._log("rx", reply)
        return reply

    def send(self, telegram: bytes) -> None:
        self._log("tx", telegram)
        self.inner.send(telegram)

    def close(self) -> None:
        self.inner.close()


def _scripted_session(b) -> None:
    """A short session touching the common commands; brick errors are part of the evidence, not failures."""
    from nxt_proto import status
    from nxt_proto.constants import SensorMode, SensorType

    from .motor import Motor

    steps: list[Callable[[], Any]] = [
        b.get_firmware_version, b.get_device_info, b.get_battery_level_mv, b.keep_alive,
        lambda: b.set_input_mode(0, SensorType.SWITCH, SensorMode.BOOLEAN),
        lambda: b.sleep(0.05), lambda: b.get_input_values(0),
        lambda: b.get_output_state(0), lambda: b.reset_motor_position(0, False),
        lambda: Motor(b, 0).turn(50, 90), lambda: b.get_output_state(0),
        lambda: b.play_tone(440, 50), lambda: b.list_files("*.*"),
        lambda: b.get_current_program_name(), lambda: b.get_input_values(1),
    ]
    for step in steps:
        try:
            step()
        except status.StatusError:
            pass


def _trace_args(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="trace_cmd", metavar="record|proxy|replay")
    sub.required = True
    rec = sub.add_parser("record", help="run a scripted session and write its telegrams as JSON lines")
    rec.add_argument("out", help="output .jsonl file ('-' = stdout)")
    prx = sub.add_parser("proxy", help="relay any client's requests to --brick and record them (until Ctrl-C)",
                         description="Serve the emulator's endpoints, relay every request to --brick, write every "
                                     "telegram to OUT as `trace record` does. Default endpoint: --pty.")
    prx.add_argument("out", help="output .jsonl file")
    prx.add_argument("--pty", action="store_true", help="a pseudo-terminal with Bluetooth framing (serial://)")
    prx.add_argument("--tcp", metavar="HOST:PORT", help="Bluetooth framing over TCP (tcp://); :0 picks a port")
    prx.add_argument("--nxt-server", metavar="HOST:PORT", help="nxt-python's socket dialect (nxt-server://)")
    prx.add_argument("--ready-file", help="write the endpoints as JSON here once they listen")
    prx.add_argument("--timeout", type=float, default=1.0, help="seconds to wait for the brick's reply (1.0)")
    rep = sub.add_parser("replay", help="send a recorded trace's requests to --brick and compare the replies")
    rep.add_argument("trace", help="a .jsonl trace from `trace record`")
    rep.add_argument("--ignore", default="", help="comma-separated reply fields not to compare (e.g. voltage_mv)")
    rep.add_argument("--no-timing", action="store_true", help="send as fast as possible instead of at the "
                                                             "recorded times")
    for q in (rec, prx, rep):
        q.add_argument("--brick", default=argparse.SUPPRESS, help="brick URL")


def _reply_fields(data: bytes) -> tuple[int, dict[str, Any]] | None:
    """(status, {field: value}) of a reply telegram; None if it names no known command."""
    from nxt_proto import codec
    from nxt_proto.commands import COMMANDS
    from nxt_proto.status import NXTError, StatusError

    if len(data) < 3:
        return None
    cmd = COMMANDS.get((data[1] >= 0x80, data[1]))
    if cmd is None:
        return None
    try:
        msg = codec.decode_reply(data, cmd)
    except StatusError as exc:
        msg = exc.reply
    except NXTError:
        msg = None
    return data[2], ({} if msg is None else msg._asdict())


#: `nxt-hil emulate --trace` writes "in"/"out" (seen from the brick); `trace record`/`proxy` "tx"/"rx" (the host)
_DIRECTIONS = {"in": "tx", "out": "rx"}


def _load_trace(path: str) -> list[dict[str, Any]]:
    try:
        with open(path) as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise CliError(f"trace replay: cannot read {path!r}: {exc.strerror}") from None
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            if rec.get("dir") == "note":  # `trace proxy`: the request before it got no reply from the brick
                out.append({"dir": "note", "text": str(rec.get("text", "")), "t_ms": float(rec.get("t_ms", 0.0))})
                continue
            rec["dir"] = _DIRECTIONS.get(rec["dir"], rec["dir"])
            if rec["dir"] not in ("tx", "rx"):
                raise ValueError(f"dir {rec['dir']!r}")
            rec["data"] = bytes.fromhex(rec["hex"])
            rec["t_ms"] = float(rec.get("t_ms", 0.0))
        except (ValueError, KeyError, TypeError) as exc:
            raise CliError(f"{path}:{i}: not a trace record {{\"t_ms\", \"dir\", \"hex\"}}: {exc}") from None
        out.append(rec)
    return out


def _trace(args: argparse.Namespace) -> int:
    from nxt_proto import describe
    from nxt_proto.codec import reply_wanted

    from .brick import Brick

    if args.trace_cmd == "record":
        rec = RecordingTransport(_transport(args))
        with Brick(rec) as b:
            _scripted_session(b)
        text = "".join(json.dumps(r) + "\n" for r in rec.records)
        if args.out == "-":
            sys.stdout.write(text)
        else:
            with open(args.out, "w") as fh:
                fh.write(text)
            _out(f"recorded {sum(r['dir'] == 'tx' for r in rec.records)} requests to {args.out}")
        return 0

    if args.trace_cmd == "proxy":
        return _trace_proxy(args)

    records = _load_trace(args.trace)
    ignore = {f.strip() for f in args.ignore.split(",") if f.strip()}
    transport = _transport(args)
    sent = same = differ = skipped = 0
    try:
        clock, t0 = transport.clock, transport.clock.monotonic()
        i = 0
        while i < len(records):
            r = records[i]
            i += 1
            if r["dir"] != "tx":
                continue
            if not args.no_timing:
                clock.sleep(r["t_ms"] / 1e3 - (clock.monotonic() - t0))
            tx = r["data"]
            sent += 1
            if not reply_wanted(tx):
                transport.send(tx)
                continue
            following = records[i]["dir"] if i < len(records) else None
            expected = records[i]["data"] if following == "rx" else None
            i += following in ("rx", "note")
            try:
                got = transport.request(tx)
            except Exception as exc:  # a time-out is a difference worth reporting, not a crash
                got, err = None, exc
            if following == "note":  # the recorded brick never answered it: nothing to compare with
                skipped += 1
                continue
            diffs = _compare(expected, got, ignore)
            if not diffs:
                same += 1
                continue
            differ += 1
            _out(f"request {sent}: {describe(tx)}")
            for d in diffs:
                _out(f"  {d}")
            if got is None:
                _out(f"  error: {err}")
    finally:
        transport.close()
    _out(f"replayed {sent} requests: {same} replies identical, {differ} differ"
         + (f", {skipped} not compared (no reply was recorded)" if skipped else ""))
    return 1 if differ else 0


def _trace_proxy(args: argparse.Namespace) -> int:
    import signal
    import threading

    from emulator.serve import parse_address, write_ready

    from .proxy import Proxy

    if not args.timeout > 0:
        raise CliError(f"trace proxy: --timeout must be > 0 s, got {args.timeout:g}")
    try:
        tcp = parse_address(args.tcp, sys.stderr) if args.tcp else None
        nxt = parse_address(args.nxt_server, sys.stderr) if args.nxt_server else None
    except ValueError as exc:
        raise CliError(f"trace proxy: {exc}") from None
    _check_url(args.brick)
    done = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():  # Ctrl-C and SIGTERM are the normal stop, from the
        previous = {sig: signal.signal(sig, lambda signum, frame: done.set())  # start until the motors are stopped
                    for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            proxy = Proxy(args.brick, args.out, pty=args.pty or not (tcp or nxt), tcp=tcp, nxt_server=nxt,
                          timeout_s=args.timeout)
        except OSError as exc:
            raise CliError(f"trace proxy: {exc}") from None
        try:
            for name, where in proxy.endpoints.items():
                print(f"nxt-hil trace proxy: {name} {where} -> {args.brick}", file=sys.stderr)
            for text in proxy.warnings:
                print(f"nxt-hil trace proxy: warning: {text}", file=sys.stderr)
            if args.ready_file:
                write_ready(args.ready_file, proxy.endpoints)
            while not done.wait(0.2) and proxy.relay.failed is None:
                pass
        finally:
            proxy.close()
            print(f"nxt-hil trace proxy: recorded {proxy.counts['tx']} requests and {proxy.counts['rx']} replies "
                  f"to {args.out}", file=sys.stderr)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if proxy.relay.failed is not None:
        print(f"nxt-hil: trace proxy: {proxy.relay.failed}", file=sys.stderr)
        return 1
    return 0


def _compare(expected: bytes | None, got: bytes | None, ignore: set[str]) -> list[str]:
    from nxt_proto import describe

    if expected == got:
        return []
    if expected is None or got is None:
        return [f"recorded: {describe(expected) if expected else '(no reply)'}",
                f"got:      {describe(got) if got else '(no reply)'}"]
    a, b = _reply_fields(expected), _reply_fields(got)
    if a is None or b is None or a[0] != b[0] or not a[1] or not b[1]:
        return [f"recorded: {describe(expected)}", f"got:      {describe(got)}"]
    return [f"{k}: recorded {v!r}, got {b[1].get(k)!r}" for k, v in a[1].items()
            if k not in ignore and v != b[1].get(k)]


# -- registry, parser, main ----------------------------------------------------------------------------------------

register_command("decode", _decode_args, _decode, "describe telegrams given in hex")
register_command("emulate", _emulate_args, _emulate, "serve a virtual brick (pty, TCP, nxt-server)",
                 passthrough=True)
register_command("info", lambda p: None, _info, "name, address, firmware, battery, free flash")
register_command("files", _files_args, _files, "list, download, upload, delete files on the brick")
register_command("motor", _motor_args, _motor, "run or turn a motor")
register_command("sensor", _sensor_args, _sensor, "read a sensor")
register_command("trace", _trace_args, _trace, "record a session's telegrams / replay them against a brick")
register_command("diag", _diag_args, _diag, "round-trip latency and request rate of the link")

#: command module → why it failed to load (its commands are then missing; the message says so).
_LOAD_ERRORS: dict[str, str] = {}
_loaded: set[str] = set()


def _load_module(target: str) -> None:
    """Import command module ``target`` (``pkg.mod`` or ``pkg.mod:function``, default function ``register``) once
    and call ``register(register_command)``; a module that is not installed is skipped, one that fails is
    remembered, and neither takes ``decode`` and friends down with it."""
    if target in _loaded:
        return
    _loaded.add(target)
    name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(name)
        register = getattr(module, attr or "register", None)
        if not callable(register):
            raise TypeError(f"{name} defines no {attr or 'register'}(register_command)")
        register(register_command)
    except ModuleNotFoundError as exc:
        if exc.name is not None and (name == exc.name or name.startswith(exc.name + ".")):
            return
        _LOAD_ERRORS[target] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:
        _LOAD_ERRORS[target] = f"{type(exc).__name__}: {exc}"


def _load_commands(argv: Sequence[str] | None) -> None:
    """The project's command modules always; installed entry points only when ``argv`` names no known command."""
    for name in COMMAND_MODULES:
        _load_module(name)
    if argv and argv[0] in _REGISTRY:
        return
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if not argv or argv[0].startswith("-") or ep.name == argv[0]:
            _load_module(ep.value)


class _Parser(StrictParser):
    """The CLI's parsers (every sub-command's too): no abbreviations, an unknown flag refused with the command's list
    (:class:`hil.cliapi.StrictParser`), one-line errors: ``nxt-hil: lab sysid: argument --duration: …`` (exit 2)."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.partition(" ")[2]
        where = f"{command}: " if command else ""
        self.exit(2, f"nxt-hil: {where}{message} (see `{self.prog} --help`)\n")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``nxt-hil`` parser.  Given the ``argv`` about to be parsed, only the command it names gets its arguments
    declared (the others are listed by name and help), so that start-up does not import every lab; without it,
    every command is complete."""
    _load_commands(argv)
    parser = _Parser(prog="nxt-hil", description="LEGO NXT hardware-in-the-loop bridge and "
                                                                 "firmware emulator")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    default_brick = os.environ.get("NXT_BRICK", DEFAULT_BRICK)
    chosen = None if argv is None else (argv[0] if argv and argv[0] in _REGISTRY else "")
    for cmd in _REGISTRY.values():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        p.set_defaults(_run=cmd.run)
        if chosen is not None and cmd.name != chosen:
            continue
        p.add_argument("--brick", default=default_brick, metavar="URL",
                       help=f"brick URL: emu://, usb://, bt://ADDR, serial://PATH, tcp://HOST:PORT "
                            f"(default {default_brick})")
        cmd.add_arguments(p)
    return parser


def _label(args: argparse.Namespace) -> str:
    """``files get``, ``lab sysid``, ``decode``: the command as typed, for error messages."""
    sub = next((getattr(args, k) for k in ("files_cmd", "trace_cmd", "name") if isinstance(getattr(args, k, None),
                                                                                            str)), None)
    return f"{args.command} {sub}" if sub else args.command


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc) or type(exc).__name__


def _exit_code(exc: BaseException) -> int | None:
    """2 for bad input, 1 for a brick or link failure, None for a bug (the traceback is then worth having)."""
    from nxt_proto.status import NXTError

    if isinstance(exc, (CliError, ValueError)):
        return 2
    if isinstance(exc, OSError) and exc.filename is not None:
        return 2  # a local file: a path the user gave
    if isinstance(exc, (NXTError, OSError)):
        return 1
    labs = sys.modules.get("hil.labs.common")
    if labs is not None and isinstance(exc, labs.LabError):
        return 1
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``nxt-hil``; returns the exit code (the console script exits with it)."""
    from .brick import install_signal_handlers

    from_console = argv is None
    if from_console and "numpy" not in sys.modules:
        # Every matrix a command meets is small (4x4 designs, short records): OpenBLAS's worker threads only spin
        # after each call, ~0.4 s of CPU in a 1 s lab on the other core.  A user's own setting wins.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    passthrough = _REGISTRY.get(argv[0]) if argv else None
    try:
        if passthrough is not None and passthrough.passthrough:
            args = argparse.Namespace(command=argv[0], argv=argv[1:], brick=os.environ.get("NXT_BRICK", DEFAULT_BRICK),
                                      _run=passthrough.run)
        else:
            args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse has printed its message
        if exc.code and argv and argv[0] not in _REGISTRY and _LOAD_ERRORS:
            failed = "; ".join(f"{name} ({why})" for name, why in _LOAD_ERRORS.items())
            print(f"nxt-hil: {argv[0]}: these command modules failed to load: {failed}", file=sys.stderr)
        return int(exc.code or 0)
    restore = install_signal_handlers()
    if from_console:
        # The interpreter's and the imports' objects live as long as the process: keep the collector from walking
        # them on every full collection (~40-50 ms of a 1 s lab).  Not when called in a process that goes on
        # (tests, a user's script), whose garbage up to here would then never be collected.
        gc.freeze()
    try:
        code = args._run(args)
        return 0 if code is None else int(code)
    except KeyboardInterrupt:
        print(f"nxt-hil: {_label(args)}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        code = _exit_code(exc)
        if code is None:
            raise
        print(f"nxt-hil: {_label(args)}: {_error_text(exc)}", file=sys.stderr)
        return code
    finally:
        restore()


if __name__ == "__main__":
    sys.exit(main())
