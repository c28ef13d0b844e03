"""The Comedi driver's options (``driver.options`` in the YAML), validated in this one place.

::

    driver:
      name: comedi
      options:
        device: /dev/comedi0
        ao: {subdevice: null, channels: [0, 1], ranges: [0, 0], aref: ground}
        encoder:
          source: counter              # or loopback_fixture (a test fixture, see drivers/comedi/loopback.py)
          ...                          # the keys of that source, below

``encoder.source: counter`` (the driver's encoder path): one counter subdevice per joint in
quadrature mode (NI GPCT style).  ``encoder.source: loopback_fixture`` closes the loop through the
device's own analog input (comedi_test: AO channel k reads back on AI channel k) and a simulated
plant; it is a hardware-in-the-loop *fixture*, not an encoder.  Errors name
``driver.options.<key>`` like every config error.
"""
from __future__ import annotations

from typing import Any

from drivers.sim.servo import OPTIONS as SIM_OPTIONS
from stack.config import Bool, Choice, Mapping, Number, Optional_, Spec, String, Vector, validate_options
from stack.errors import ConfigError

COUNTING_MODES = ["x4", "x2", "x1"]


class BySource(Spec):
    """A mapping whose ``source`` key selects which Mapping spec applies (``Tagged`` keyed by source)."""

    def __init__(self, variants: dict[str, Mapping], default_source: str, doc: str = "") -> None:
        super().__init__({"source": default_source}, doc)
        self.variants = variants

    def validate(self, value: Any, path: str, ctx: dict) -> Any:
        if not isinstance(value, dict):
            raise ConfigError(f"expected a mapping with a 'source' key, got {value!r}", path)
        source = Choice(list(self.variants)).validate(value.get("source", self.default["source"]),
                                                      f"{path}.source", ctx)
        rest = {k: v for k, v in value.items() if k != "source"}
        return {"source": source, **self.variants[source].validate(rest, path, ctx)}


def _per_joint(start: int = 0) -> Any:
    return lambda ctx: list(range(start, start + ctx["joints"]))


def _distinct(key: str) -> Any:
    def check(options: dict, path: str) -> None:
        values = options[key]
        if len(set(values)) != len(values):
            raise ConfigError(f"expected one distinct channel per joint, got {values}", f"{path}.{key}")
    return check


CHANNEL = Number(integer=True, min=0, max=0xFFFF)
SUBDEVICE = Number(integer=True, min=0, max=255)
RANGE = Number(integer=True, min=0, max=255)

AO = Mapping({
    "subdevice": Optional_(SUBDEVICE, doc="analog-output subdevice (null: the device's first AO subdevice)"),
    "channels": Vector(CHANNEL, "joints", _per_joint(), doc="AO channel per joint"),
    "ranges": Vector(RANGE, "joints", lambda ctx: [0] * ctx["joints"],
                     doc="range index per joint (comedi_get_range); must cover ±robot.volt_limit_V"),
    "aref": Choice(["ground", "common", "diff", "other"], "ground", doc="analog reference"),
}, check=_distinct("channels"))

COUNTER = Mapping({
    "device": Optional_(String(), doc="the counters' device (null: driver.options.device)"),
    "subdevices": Vector(Optional_(SUBDEVICE), "joints", lambda ctx: [None] * ctx["joints"],
                         doc="counter subdevice per joint (null: the j-th counter subdevice)"),
    "channel": Number(0, integer=True, min=0, max=0xFFFF, doc="channel read on each counter subdevice"),
    "mode": Choice(COUNTING_MODES, "x4", doc="quadrature decoding: counts per encoder line"),
    "index": Bool(False, doc="reset the count on the Z (index) pulse"),
    "pfi_a": Optional_(Vector(Number(integer=True, min=0, max=63)), doc="PFI line of A per joint (null: the card's default routing)"),
    "pfi_b": Optional_(Vector(Number(integer=True, min=0, max=63)), doc="PFI line of B per joint"),
    "pfi_z": Optional_(Vector(Number(integer=True, min=0, max=63)), doc="PFI line of Z per joint"),
    "initial_count": Number(0, integer=True, min=0, doc="count loaded at open"),
})

LOOPBACK = Mapping({
    "ai_subdevice": Optional_(SUBDEVICE, doc="analog-input subdevice (null: the device's first AI subdevice)"),
    "ai_channels": Optional_(Vector(CHANNEL), doc="AI channel reading back each joint's AO (null: ao.channels)"),
    "ai_range": Number(0, integer=True, min=0, max=255, doc="AI range index"),
    "max_readback_error_lsb": Number(1.0, positive=True, doc="a read-back further off the command faults"),
    **SIM_OPTIONS.fields,          # substeps, noise_counts, seed, initial_deg of the simulated plant
})

OPTIONS = Mapping({
    "device": String("/dev/comedi0", doc="Comedi device file"),
    "ao": AO,
    "encoder": BySource({"counter": COUNTER, "loopback_fixture": LOOPBACK}, "counter"),
})


def validate(options: dict, robot: dict) -> dict:
    """Validated options with every default filled in."""
    return validate_options(OPTIONS, dict(options), robot)
