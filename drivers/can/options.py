"""The CAN driver's options (``driver.options`` in the YAML), validated by the driver itself.

Errors name ``driver.options.<key>`` like every config error.  The same options configure the
simulated drive when it runs in process (``simulated_drive``) or standalone (``servostack drive``).
"""
from __future__ import annotations

from typing import Any

from drivers.can.busload import cyclic_load, require_capacity
from drivers.can.protocol import MAX_NODE, MIN_NODE, WATCHDOG_MAX_MS, WATCHDOG_MIN_MS
from drivers.sim.servo import OPTIONS as SIM_OPTIONS, check_plant
from stack.config import validate_options
from stack.config import Bool, Mapping, Number, Optional_, Spec, String, Vector
from drivers.drive_limits import LIMIT_OPTIONS, check_options as check_limit_options
from stack.errors import ConfigError

LOG_SUFFIXES = (".log", ".asc", ".blf")
MIN_WATCHDOG_S = WATCHDOG_MIN_MS / 1000      # the range SET_WATCHDOG accepts (protocol.py)
MAX_WATCHDOG_S = WATCHDOG_MAX_MS / 1000


class TickList(Spec):
    """A list (any length) of non-negative tick numbers; the default is empty."""

    def __init__(self, doc: str = "") -> None:
        super().__init__([], doc)
        self.item = Number(integer=True, min=0)

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"expected a list of tick numbers, got {value!r}", path)
        return [self.item.validate(v, f"{path}[{i}]", ctx) for i, v in enumerate(value)]


def _check(options: dict, path: str) -> None:
    nodes = options["node_ids"]
    if len(set(nodes)) != len(nodes):
        raise ConfigError(f"expected distinct node ids, got {nodes}", f"{path}.node_ids")
    requested = options["watchdog_s"]
    if requested is not None and requested > options["watchdog_max_s"]:
        raise ConfigError(f"expected at most watchdog_max_s = {options['watchdog_max_s']}, got {requested}",
                          f"{path}.watchdog_s")
    check_limit_options(options, path)
    log_file = options["log_file"]
    if log_file is not None and not log_file.lower().endswith(LOG_SUFFIXES):
        raise ConfigError(f"expected a file name ending in {', '.join(LOG_SUFFIXES)}, got {log_file!r}",
                          f"{path}.log_file")


OPTIONS = Mapping({
    "interface": String("virtual", doc="python-can interface: virtual, socketcan, pcan, ..."),
    "channel": String("servostack", doc="python-can channel (vcan0, can0, a virtual bus name)"),
    "bitrate": Number(1_000_000, integer=True, min=10_000, max=1_000_000, doc="bit/s (bus load, adapters)"),
    "node_ids": Vector(Number(integer=True, min=MIN_NODE, max=MAX_NODE), "joints",
                       lambda ctx: list(range(1, ctx["joints"] + 1)), doc="drive node id per joint"),
    "feedback_timeout_s": Number(0.002, positive=True, max=10.0, doc="feedback deadline per tick"),
    "missed_ticks_fault": Number(3, integer=True, min=1, max=3,
                                 doc="consecutive ticks without a joint's feedback before DRIVE_TIMEOUT "
                                     "(the ServoIO base class's stale-tick rule, per joint)"),
    "presence_timeout_s": Number(1.0, positive=True, max=60.0, doc="heartbeat wait at open"),
    "watchdog_s": Optional_(Number(min=MIN_WATCHDOG_S, max=MAX_WATCHDOG_S),
                            doc="drive watchdog to set at enable (null: keep the drive's)"),
    "watchdog_max_s": Number(0.1, min=MIN_WATCHDOG_S, max=MAX_WATCHDOG_S, doc="refuse to enable above this"),
    "owner_token": Optional_(Number(integer=True, min=1, max=255),
                             doc="this controller's owner token in ENABLE/COMMAND/DISABLE (null: random)"),
    "send_retries": Number(3, integer=True, min=0, max=100),
    "send_backoff_s": Number(0.0001, min=0.0, max=1.0, doc="first back-off; doubles per retry"),
    "simulated_drive": Optional_(Bool(), doc="run the simulated drive in process (default: on virtual)"),
    "log_file": Optional_(String(), doc="CAN log, format by suffix: .log (candump), .asc, .blf"),
    "realtime": Bool(False, doc="set by --realtime: the in-process drive runs on its own thread"),
    "drive_watchdog_s": Number(0.1, min=0.0, max=MAX_WATCHDOG_S,
                               doc="the simulated drive's power-on watchdog (0 = off: ENABLE refused)"),
    "drive_volt_limit_V": Optional_(Vector(Number(positive=True), "joints"),
                                    doc="the simulated drive's own voltage limit (null: robot.volt_limit_V)"),
    **LIMIT_OPTIONS,      # drive_position_limits_deg, drive_velocity_limit_deg_s, drive_brake_decel_deg_s2
    "drive_silent_after_s": Optional_(Number(min=0.0),
                                      doc="fault injection: the in-process drive falls silent after this "
                                          "much simulated time"),
    "drive_drop_feedback_ticks": TickList(doc="fault injection: the in-process drive sends no FEEDBACK for "
                                            "these ticks (SYNC numbers, unwrapped)"),
    **SIM_OPTIONS.fields,          # substeps, noise_counts, seed, initial_deg of the simulated plant
}, check=_check)


def validate(options: dict, robot: dict) -> dict:
    """Validated options with defaults filled; ``simulated_drive`` resolved to a bool."""
    opts = validate_options(OPTIONS, dict(options), robot)
    if opts["simulated_drive"] is None:
        opts["simulated_drive"] = opts["interface"] == "virtual"
    check_robot(robot)
    require_capacity(cyclic_load(robot["joints"], robot["period_s"], opts["bitrate"]))   # check == run
    if opts["simulated_drive"]:
        check_plant(robot, opts, options)
    return opts


def check_robot(robot: dict) -> None:
    """The protocol carries 32-bit encoder counters and 16-bit D/A counts."""
    if robot["encoder"]["counter_bits"] > 32:
        raise ConfigError(f"the CAN protocol carries counters of up to 32 bits, got "
                          f"{robot['encoder']['counter_bits']}", "robot.encoder.counter_bits")
    if robot["dac"]["bits"] > 16:
        raise ConfigError(f"the CAN protocol carries D/A commands of up to 16 bits, got {robot['dac']['bits']}",
                          "robot.dac.bits")
