"""The ``servostack`` command line: ``run``, ``check``, ``drive`` and ``identify``; ``configs``,
``drivers``, ``plot`` and the global flags come from ``stack.cli_tools``.  Bare ``servostack``
prints the help and exits 0.

Exit status: 0 done; 1 the run stopped on a fault (safe stop done, results written); 2 bad input
(config or command line: one clear line, no traceback); 3 drive or bus unavailable; 130 / 143
interrupted by SIGINT / SIGTERM (safe stop done, results written).

Signals are never lost: ``run`` installs its SIGINT / SIGTERM handlers on its first line, before the
config is read or the driver made; a signal that arrives before the control loop exists is handed
to it as soon as it does, and the loop then never enables the servo.  ``servostack reset CONFIG``
is the explicit fault reset (CiA 402 "fault reset"): it opens the drive, clears its latched fault
and leaves it disabled (exit 0; 3 if the drive cannot be reached).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path
from typing import Sequence

from stack.cli_tools import number_in, numbers_in
from stack.errors import ConfigError, DriveError, ServostackError
from stack.inputs import invocation
from stack.servoio import Fault, FaultCode

EXIT_OK, EXIT_FAULT, EXIT_BAD_INPUT, EXIT_UNAVAILABLE = 0, 1, 2, 3
SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad command lines as ConfigError (exit 2, one line)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError(message, "command line")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="servostack", description="PD/PID + neural-network trajectory control (Jiang 2010) "
                                                "on simulated and real servo drives.")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)     # bare `servostack`: help, exit 0

    run = sub.add_parser("run", help="run trial 0 (PD only) and learning trials 1..N")
    run.add_argument("config")
    run.add_argument("--trials", type=int, help="learning trials after the PD-only trial 0")
    run.add_argument("--driver", help="driver name (entry point in servostack.drivers)")
    run.add_argument("--out", help="results directory (default: results/<config name>)")
    run.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE",
                     help="override a config key (VALUE is read as YAML)")
    run.add_argument("--realtime", action="store_true", help="pace the loop on the clock at the period")
    run.add_argument("--can-log", metavar="FILE", help="log the CAN traffic (.log, .asc, .blf by suffix)")
    run.add_argument("--weights", metavar="FILE", help="resume learning from a weights file")
    run.add_argument("--accept-weights-mismatch", action="store_true",
                     help="load --weights trained with another robot or controller anyway")
    run.add_argument("--quiet", action="store_true", help="no progress lines")
    run.add_argument("--run-infeasible", action="store_true",
                     help="run a trajectory the robot model cannot follow within the voltage limit "
                          "(default: refused, exit 2; = --set trajectory.feasibility=warn)")
    run.add_argument("--live", nargs="?", const="127.0.0.1:0", metavar="HOST:PORT",
                     help="serve a live view of the loop on HOST:PORT (default 127.0.0.1, any free port)")

    check = sub.add_parser("check", help="validate a config and print it resolved")
    check.add_argument("config")
    check.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE")
    check.add_argument("--driver", help="validate for this driver, as run --driver does")

    drive = sub.add_parser("drive", help="run a simulated drive on a CAN bus")
    drive.add_argument("config")
    drive.add_argument("--protocol", default="can",
                       help="drive protocol: can (servostack's own), cia402 (CANopen CiA 402, needs canopen)")
    drive.add_argument("--interface", help="python-can interface (socketcan, virtual, ...)")
    drive.add_argument("--channel", help="CAN channel (vcan0, ...)")
    drive.add_argument("--bitrate", type=int)
    drive.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE")

    reset = sub.add_parser("reset", help="clear a latched fault or e-stop of the drive (explicit fault reset)")
    reset.add_argument("config")
    reset.add_argument("--driver", help="driver name (entry point in servostack.drivers)")
    reset.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE")

    ident = sub.add_parser("identify", help="identify the dead band or the friction of each joint")
    kinds = ident.add_subparsers(dest="what", required=True, parser_class=_Parser)
    dz = kinds.add_parser("deadzone", help="slow open-loop voltage ramps per joint and direction")
    fr = kinds.add_parser("friction", help="steady-velocity tests: fit u = d_c sign(ω) + f_v ω")
    for q in (dz, fr):
        q.add_argument("config")
        q.add_argument("--driver")
        q.add_argument("--set", action="append", default=[], metavar="dotted.key=VALUE")
        q.add_argument("--positions", type=numbers_in(-360.0, 360.0), metavar="DEG,DEG,...", help="joint positions to test at")
    dz.add_argument("--out", metavar="FILE.yaml", help="write a YAML fragment a config can extend")
    dz.add_argument("--ramp", type=number_in(0.0, 100.0, low_open=True), default=0.2, metavar="V_PER_S",
                    help="ramp rate (default 0.2 V/s; at most 100)")
    dz.add_argument("--repeats", type=int, default=3)
    dz.add_argument("--no-band-test", action="store_true", help="skip the moving band test")
    fr.add_argument("--out", metavar="FILE.json", help="write the fit as JSON")
    fr.add_argument("--speeds", type=numbers_in(0.0, 50.0, low_open=True), metavar="RAD_S,...", default=None,
                    help="test speeds, each above 0 and at most 50 rad/s")
    fr.add_argument("--distance", type=number_in(0.0, 720.0, low_open=True), default=30.0, metavar="DEG",
                    help="travel per test (above 0, at most 720 deg)")
    from stack.sweep import add_parser as add_sweep
    COMMANDS["sweep"] = add_sweep(sub)   # servostack sweep (stack.sweep)
    from stack.tune import add_parser as add_tune
    COMMANDS["tune"] = add_tune(sub)     # servostack tune (stack.tune)
    from stack.cli_tools import install
    COMMANDS.update(install(p, sub))     # --version, -v, --log-level, --json; configs, drivers, plot
    return p


def _load(args: argparse.Namespace) -> dict:
    """The config of the command line, through the one validation path (``stack.inputs``)."""
    from stack.inputs import load_for
    return load_for(args)


def _table(summary: dict) -> str:
    rows = ["trial  learning  rms err [deg]       max err [deg]       rms vel err [deg/s]  nn share     rms u [V]    faults"]
    for t in summary["trials"]:
        def f(key: str, fmt: str = "{:8.4f}") -> str:
            return " ".join(fmt.format(v) if v is not None else "     n/a" for v in t[key])
        faults = ", ".join(x["code"] for x in t["faults"]) or "-"
        rows.append(f"{t['trial']:>5}  {'yes' if t['learning'] else 'no':>8}  {f('rms_position_error_deg')}  "
                    f"{f('max_position_error_deg')}  {f('rms_velocity_error_deg_s', '{:9.3f}')}  "
                    f"{f('nn_effort_share', '{:5.2f}')}  {f('rms_voltage', '{:5.2f}')}  {faults}")
    flat = summary.get("learning_flattens_after_trial")
    if flat and any(v is not None for v in flat):
        rows.append(f"learning curve flattens after trial (per joint): {flat}")
    return "\n".join(rows)


class _SignalStop:
    """SIGINT / SIGTERM handlers for ``run``, installed at once; the signals received are kept and
    handed to the control loop whenever it exists (so none is lost during start-up)."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self._loop = None
        self._previous = {s: signal.signal(s, self._on_signal) for s in SIGNAL_EXIT}
        # a signal a launcher held blocked (pending) is delivered now, to these handlers
        self._mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, list(SIGNAL_EXIT))

    def _fault(self) -> Fault:
        return Fault(FaultCode.INTERRUPTED, None, signal.Signals(self.received[0]).name)

    def _on_signal(self, signum: int, _frame: object) -> None:
        self.received.append(signum)
        if self._loop is not None:
            self._loop.request_stop(self._fault())

    def attach(self, loop: object) -> None:
        """From now on a signal stops ``loop``; one received already does so at once."""
        self._loop = loop
        if self.received:
            loop.request_stop(self._fault())

    def status(self) -> int | None:
        return SIGNAL_EXIT.get(signal.Signals(self.received[0]), 130) if self.received else None

    def restore(self) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        signal.pthread_sigmask(signal.SIG_SETMASK, self._mask)


def cmd_run(args: argparse.Namespace, stop: _SignalStop | None = None) -> int:
    stop = stop or _SignalStop()         # main() installs it on its first line; no signal is lost
    try:
        return _run(args, stop)
    finally:
        stop.restore()


def _run(args: argparse.Namespace, stop: _SignalStop) -> int:
    from stack.pacing import realtime_line
    from stack.runner import build_runner, execute

    from stack.inputs import check_run_args
    cfg = _load(args)
    name = cfg["driver"]["name"]
    if args.realtime and name == "can":            # the simulated drive on its own thread, wall clock
        cfg["driver"]["options"]["realtime"] = True
    out = check_run_args(args, cfg)         # --trials, --weights, the memory estimate, --out: before anything runs
    from stack.cli_tools import emit_json, want_json
    from stack.progress import TrialProgress
    progress = None if args.quiet else TrialProgress()
    runner = build_runner(cfg, realtime=args.realtime, weights=args.weights, progress=progress,
                          accept_weights_mismatch=args.accept_weights_mismatch)
    if progress is not None:
        runner.on_trial = progress.on_trial
    live = None
    if args.live:                     # the view in its own process, fed by a shared-memory ring
        from stack.live import attach
        live = attach(runner, args.live, lambda m: print(m, file=sys.stderr, flush=True))
    stop.attach(runner.loop)          # a signal received during start-up stops the loop at once
    try:
        if progress:
            progress(f"servostack run: {cfg['name']} on driver {name!r}, "
                     f"{runner.ticks_per_trial} ticks/trial at {runner.period_s * 1e3:g} ms"
                     + (", real time" if args.realtime else ", simulated time"))
            load = runner.io.stats().get("bus_load_pct")
            if load is not None:
                progress(f"bus load {load:.1f} % of the bit rate (worst-case bit stuffing)"
                         + ("  WARNING: above 70 %" if load > 70.0 else ""))
        summary = execute(runner, args.trials, out, invocation=invocation(args))
    finally:
        if progress is not None:
            progress.close()
        if live is not None:
            live.close()
    from stack.progress import realtime_text
    honest = realtime_line(summary["realtime_run"]) if "realtime_run" in summary else ""
    written = f"results written to {out}/" if runner.results_written else ""
    if not written:
        print(f"no trial was recorded: the results in {out}/ were left as they were", file=sys.stderr)
    text = "\n".join(x for x in (_table(summary), realtime_text(summary), honest, written) if x)
    if want_json(args):
        print(text, file=sys.stderr)
        from stack.results import _clean
        emit_json(_clean(summary))
    else:
        print(text)
    if stop.status() is not None:
        return stop.status()
    if summary["faults"]:
        print(f"stopped on fault: {'; '.join(f['message'] for f in summary['faults'])}", file=sys.stderr)
        return EXIT_FAULT
    return EXIT_OK


def cmd_check(args: argparse.Namespace) -> int:
    from stack.yamlload import dump_yaml
    cfg = _load(args)
    cfg.pop("_source", None)
    from stack.cli_tools import emit_json, want_json
    if want_json(args):
        emit_json(cfg)
    else:
        print(dump_yaml(cfg), end="")
    print(f"# {args.config}: valid", file=sys.stderr)
    return EXIT_OK


def cmd_drive(args: argparse.Namespace) -> int:
    from importlib import metadata
    cfg = _load(args)
    eps = {ep.name: ep for ep in metadata.entry_points(group="servostack.simulated_drives")}
    protocol = args.protocol
    if protocol not in eps:
        known = ", ".join(sorted(eps)) or "none - is servostack installed?"
        raise ConfigError(f"no simulated drive for protocol {protocol!r}; installed: {known}", "--protocol")
    try:
        serve = eps[protocol].load()
    except ImportError as exc:
        raise DriveError(f"the {protocol} drive could not be loaded ({exc}); for cia402: "
                         "pip install 'servostack[cia402]'") from None
    return int(serve(cfg, interface=args.interface, channel=args.channel, bitrate=args.bitrate) or 0)


def cmd_reset(args: argparse.Namespace) -> int:
    """The explicit fault reset: open the drive, clear its latched fault (and the drive's own),
    leave it disabled, report.  Exit 0; 3 if the drive cannot be reached."""
    from drivers.registry import create_driver

    cfg = _load(args)
    io = create_driver(cfg["driver"]["name"], cfg["robot"], dict(cfg["driver"]["options"]))
    try:
        io.open()
        before = io.latched_fault
        io.reset_fault()
        after = io.latched_fault
    finally:
        io.disable()
        io.close()
    print(f"servostack reset: driver {cfg['driver']['name']!r}: fault reset done "
          f"(latched before: {before or 'none'}; after: {after or 'none'}); the servo is disabled")
    return EXIT_OK if after is None else EXIT_FAULT


def cmd_identify(args: argparse.Namespace) -> int:
    from drivers.registry import create_driver
    from stack import identify

    cfg = _load(args)
    if args.out:                          # checked before the drive moves, not after the experiment
        from stack.atomic import check_writable_file
        check_writable_file(args.out, "--out")
    io = create_driver(cfg["driver"]["name"], cfg["robot"], dict(cfg["driver"]["options"]))
    progress = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    try:
        if args.what == "deadzone":
            result = identify.identify_deadzone(cfg, io, ramp_V_per_s=args.ramp, positions_deg=args.positions,
                                                repeats=args.repeats, band_test=not args.no_band_test,
                                                progress=progress)
        else:
            result = identify.identify_friction(cfg, io, speeds_rad_s=args.speeds, positions_deg=args.positions,
                                                distance_deg=args.distance, progress=progress)
    finally:
        io.disable()
        io.close()
    print(json.dumps(result, indent=1, default=str))
    if args.out:
        if args.what == "deadzone":
            identify.write_fragment(result, Path(args.out), source=args.config)
        else:
            from stack.atomic import write_text_atomic
            write_text_atomic(args.out, lambda fh: fh.write(json.dumps(result, indent=1, default=str)))
        print(f"written to {args.out}", file=sys.stderr)
    return EXIT_OK


COMMANDS = {"run": cmd_run, "check": cmd_check, "drive": cmd_drive, "identify": cmd_identify,
            "reset": cmd_reset}


def main(argv: Sequence[str] | None = None) -> int:
    stop = _SignalStop()                 # first line: a signal during parsing is kept for ``run``
    try:
        try:
            parser = _parser()
            args = parser.parse_args(argv)
            from stack.cli_tools import setup_logging
            setup_logging(args)
        except BaseException:
            stop.restore()
            raise
        if args.command == "run":
            return cmd_run(args, stop)
        stop.restore()
        if stop.status() is not None:
            return stop.status()
        if args.command is None:
            parser.print_help()
            return EXIT_OK
        return COMMANDS[args.command](args)
    except ServostackError as exc:
        print(f"servostack: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("servostack: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, and the traceback only on request
        if os.environ.get("SERVOSTACK_DEBUG"):
            raise
        print(f"servostack: internal error: {type(exc).__name__}: {exc} (set SERVOSTACK_DEBUG=1 for "
              "the traceback)", file=sys.stderr)
        return EXIT_FAULT


if __name__ == "__main__":
    sys.exit(main())
