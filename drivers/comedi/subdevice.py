"""Finding and checking a Comedi subdevice and its channels: one place for the D/A, the read-back
A/D and the counters (``comedi_find_subdevice_by_type``, ``comedi_get_subdevice_type``,
``comedi_get_n_channels``), each failure a ``DriveError`` naming the option key to change."""
from __future__ import annotations

from typing import Sequence

from drivers.comedi import lib as comedi
from drivers.comedi.lib import Comedilib
from stack.errors import DriveError

KIND_NAMES = {comedi.SUBD_AI: "analog input", comedi.SUBD_AO: "analog output", comedi.SUBD_COUNTER: "a counter"}


def resolve_subdevice(lib: Comedilib, handle: int, where: str, wanted: int | None, kind: int, key: str,
                      missing: str, start: int = 0) -> int:
    """The subdevice index: ``wanted`` checked (it exists and is of ``kind``), or with ``wanted``
    None the first subdevice of ``kind`` from ``start`` (``missing`` is the error when there is none)."""
    n_sub = lib.n_subdevices(handle)
    if wanted is None:
        found = lib.find_subdevice_by_type(handle, kind, start)
        if found is None:
            raise DriveError(f"{where}: {missing} ({key})")
        wanted = found
    elif wanted >= n_sub:
        raise DriveError(f"{where}: no subdevice {wanted} (the device has {n_sub}; {key})")
    got = lib.subdevice_type(handle, wanted)
    if got != kind:
        raise DriveError(f"{where}: subdevice {wanted} is {comedi.SUBDEVICE_TYPES.get(got, got)}, "
                         f"not {KIND_NAMES.get(kind, kind)} ({key})")
    return wanted


def check_channels(lib: Comedilib, handle: int, where: str, subdevice: int, channels: Sequence[int], what: str,
                   key: str) -> None:
    """Every joint's channel exists on ``subdevice`` (``key`` is formatted with the joint's index)."""
    n_chan = lib.n_channels(handle, subdevice)
    for joint, channel in enumerate(channels):
        if channel >= n_chan:
            raise DriveError(f"{where}: {what} subdevice {subdevice} has {n_chan} channels, no channel {channel} "
                             f"({key.format(joint)})")
