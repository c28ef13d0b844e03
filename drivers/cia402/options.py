"""The CiA 402 driver's options (``driver.options``), validated in one place; errors name
``driver.options.<key>``.  The ``drive_*`` keys and the plant's keys configure the emulated drive,
in process (``emulated_drive``) or standalone (``servostack drive CONFIG --protocol cia402``).
"""
from __future__ import annotations

from drivers.drive_limits import LIMIT_OPTIONS, check_options as check_limit_options
from drivers.sim.servo import OPTIONS as SIM_OPTIONS
from typing import Any

from stack.config import Bool, Choice, Mapping, Number, Optional_, Spec, String, Vector, validate_options
from stack.errors import ConfigError

FAULT_KINDS = ["none", "emcy", "drop_out", "quick_stop", "heartbeat_loss", "silent"]


def _check(options: dict, path: str) -> None:
    nodes = options["node_ids"]
    if len(set(nodes)) != len(nodes):
        raise ConfigError(f"expected distinct node ids, got {nodes}", f"{path}.node_ids")
    if options["master_node_id"] in nodes:
        raise ConfigError(f"the master's heartbeat id must not be a drive's, got {options['master_node_id']}",
                          f"{path}.master_node_id")
    if options["heartbeat_timeout_s"] * 1000 <= options["heartbeat_ms"]:
        raise ConfigError(f"expected more than heartbeat_ms = {options['heartbeat_ms']} ms, got "
                          f"{options['heartbeat_timeout_s']:g} s", f"{path}.heartbeat_timeout_s")
    check_limit_options(options, path)
    limits = options["position_limit_counts"]
    if limits is not None:
        for j, (lo, hi) in enumerate(limits):
            if not lo < hi:
                raise ConfigError(f"expected [min, max] with min < max, got {[lo, hi]}",
                                  f"{path}.position_limit_counts[{j}]")


class Indices(Spec):
    """A list (any length) of object indices 0x0000-0xFFFF."""

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, list):
            raise ConfigError(f"expected a list of object indices, got {value!r}", path)
        return [Number(integer=True, min=0, max=0xFFFF).validate(v, f"{path}[{i}]", ctx)
                for i, v in enumerate(value)]


_INT32 = dict(integer=True, min=-(1 << 31), max=(1 << 31) - 1)

OPTIONS = Mapping({
    "interface": String("virtual", doc="python-can interface: virtual, socketcan, pcan, ..."),
    "channel": String("servostack-cia402", doc="python-can channel (can0, vcan0, a virtual bus name)"),
    "bitrate": Number(1_000_000, integer=True, min=10_000, max=1_000_000, doc="bit/s (bus load, adapters)"),
    "node_ids": Vector(Number(integer=True, min=1, max=127), "joints",
                       lambda ctx: list(range(1, ctx["joints"] + 1)), doc="CANopen node id per joint"),
    "eds": Optional_(Vector(String(), "joints"), doc="EDS/DCF file per joint (null: the shipped EDS)"),
    "master_node_id": Number(127, integer=True, min=1, max=127, doc="id of the master's heartbeat 0x700+id"),
    "torque_per_volt_Nm_per_V": Optional_(Vector(Number(positive=True), "joints"),
                                          doc="volts -> Nm (null: robot.actuator.torque_per_volt_Nm_per_V)"),
    "rated_torque_mNm": Optional_(Vector(Number(integer=True, min=1, max=(1 << 32) - 1), "joints"),
                                  doc="0x6076 to write and check (null: read the drive's)"),
    "heartbeat_ms": Number(50, integer=True, min=1, max=65535, doc="0x1017 producer heartbeat of the drives"),
    "heartbeat_timeout_s": Number(0.12, positive=True, max=60.0, doc="no heartbeat this long: DRIVE_TIMEOUT"),
    "master_heartbeat_ms": Number(50, integer=True, min=1, max=65535, doc="the master's heartbeat period"),
    "master_timeout_ms": Number(150, integer=True, min=0, max=65535,
                                doc="0x1016 consumer time in the drives (0: not monitored)"),
    "abort_connection_option": Number(1, integer=True, min=0, max=3,
                                      doc="0x6007: drive reaction to a lost master (1 fault, 3 quick stop)"),
    "quick_stop_option": Number(6, integer=True, min=0, max=8, doc="0x605A (5-8: stay in QUICK STOP ACTIVE)"),
    "max_torque_per_mille": Optional_(Vector(Number(integer=True, min=1, max=32767), "joints"),
                                      doc="0x6072 (null: what volt_limit_V maps to)"),
    "position_limit_counts": Optional_(Vector(Vector(Number(**_INT32), 2), "joints"),
                                       doc="0x607D [min, max] per joint (null: off)"),
    "following_error_window_counts": Optional_(Vector(Number(integer=True, min=0, max=0xFFFFFFFE), "joints"),
                                               doc="0x6065 (null: 0xFFFFFFFF, off)"),
    "following_error_timeout_ms": Number(10, integer=True, min=0, max=65535, doc="0x6066"),
    "velocity_every_syncs": Number(10, integer=True, min=1, max=240,
                                   doc="TPDO2 (velocity actual 0x606C) transmission type: every n-th SYNC"),
    "sdo_timeout_s": Number(0.3, positive=True, max=10.0, doc="SDO response timeout"),
    "presence_timeout_s": Number(1.0, positive=True, max=60.0, doc="wait for each node at open"),
    "state_timeout_s": Number(0.5, positive=True, max=10.0, doc="each state-machine transition"),
    "feedback_timeout_s": Number(0.002, positive=True, max=10.0, doc="wall clock: TPDO deadline per tick"),
    "emulated_drive": Optional_(Bool(), doc="run the emulated drive in process (default: on virtual)"),
    "realtime": Bool(False, doc="the in-process emulated drive on its own thread, wall-clock exchange"),
    # the emulated drive (in process or `servostack drive --protocol cia402`)
    "drive_eds": Optional_(String(), doc="the emulated drive's EDS (null: the shipped one)"),
    "drive_rated_torque_mNm": Optional_(Vector(Number(integer=True, min=1), "joints"),
                                        doc="emulated motors' 0x6076 (null: K · volt_limit_V / 2)"),
    "drive_heartbeat_ms": Number(100, integer=True, min=0, max=65535, doc="emulated drive's power-on 0x1017"),
    "drive_ignore_writes": Indices([], doc="fault injection: objects whose SDO writes do not stick"),
    **LIMIT_OPTIONS,      # drive_position_limits_deg, drive_velocity_limit_deg_s, drive_brake_decel_deg_s2
    "drive_fault": Choice(FAULT_KINDS, "none", doc="fault injection in the emulated drive"),
    "drive_fault_joint": Number(1, integer=True, min=1, max=16),
    "drive_fault_at_s": Number(1.0, min=0.0, doc="simulated time of the injected fault"),
    "drive_fault_emcy_code": Number(0x2310, integer=True, min=0x1000, max=0xFFFF,
                                    doc="EMCY code of drive_fault: emcy"),
    **SIM_OPTIONS.fields,          # substeps, noise_counts, seed, initial_deg of the simulated plant
}, check=_check)


def validate(options: dict, robot: dict) -> dict:
    """Validated options with defaults filled; ``emulated_drive`` resolved to a bool."""
    opts = validate_options(OPTIONS, dict(options), robot)
    if opts["emulated_drive"] is None:
        opts["emulated_drive"] = opts["interface"] == "virtual"
    if robot["encoder"]["counter_bits"] > 32:
        raise ConfigError(f"position actual 0x6064 is INTEGER32: counters of up to 32 bits, got "
                          f"{robot['encoder']['counter_bits']}", "robot.encoder.counter_bits")
    if not 0 < opts["drive_fault_joint"] <= robot["joints"]:
        raise ConfigError(f"expected a joint 1..{robot['joints']}, got {opts['drive_fault_joint']}",
                          "driver.options.drive_fault_joint")
    return opts
