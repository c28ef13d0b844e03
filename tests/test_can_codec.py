"""The struct codec against the shipped DBC, frame for frame (through cantools), and its robustness."""
from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings, strategies as st

from drivers.can import codec
from drivers.can.protocol import (DBC_NODES, DLC, Command, DriveState, arbitration_id, dbc_path,
                                  fault_code_from_drive)
from stack.errors import ServostackError
from stack.servoio import FaultCode

DB = cantools.database.load_file(str(dbc_path()))
FRAME_IDS = [m.frame_id for m in DB.messages]

# raw value ranges of every signal, read from the DBC itself
def _strategy(signal: cantools.database.can.Signal) -> st.SearchStrategy[int]:
    if signal.name == "State":
        return st.sampled_from([int(s) for s in DriveState])
    lo = -(1 << (signal.length - 1)) if signal.is_signed else 0
    hi = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    return st.integers(lo, hi)


def _frame_values(message: cantools.database.can.Message) -> st.SearchStrategy[dict[str, int]]:
    return st.fixed_dictionaries({s.name: _strategy(s) for s in message.signals})


@st.composite
def dbc_frames(draw: st.DrawFn) -> tuple[cantools.database.can.Message, dict[str, int]]:
    message = draw(st.sampled_from(DB.messages))
    return message, draw(_frame_values(message))


def test_dbc_lists_every_command_for_every_node() -> None:
    for node in DBC_NODES:
        for command in Command:
            if command is Command.SYNC:
                continue
            message = DB.get_message_by_frame_id(arbitration_id(node, command))
            assert message.length == DLC[command]
            assert not message.is_extended_frame
            assert tuple(s.name for s in message.signals) == codec.SIGNALS[command]
    sync = DB.get_message_by_frame_id(arbitration_id(0, Command.SYNC))
    estop = DB.get_message_by_frame_id(arbitration_id(0, Command.ESTOP))
    assert (sync.length, estop.length) == (DLC[Command.SYNC], DLC[Command.ESTOP])


def test_struct_sizes_match_the_dlc_table() -> None:
    for command, packer in codec.STRUCTS.items():
        assert packer.size == DLC[command]


@settings(max_examples=400, deadline=None)
@given(dbc_frames())
def test_codec_encodes_like_cantools(frame: tuple) -> None:
    message, values = frame
    node, command = codec.classify(message.frame_id)
    frame_id, payload = codec.encode(command, node, **values)
    assert frame_id == message.frame_id
    assert payload == message.encode(values, scaling=False, strict=True)


@settings(max_examples=400, deadline=None)
@given(dbc_frames())
def test_codec_decodes_like_cantools_and_round_trips(frame: tuple) -> None:
    message, values = frame
    payload = message.encode(values, scaling=False)
    command, node, decoded = codec.decode(message.frame_id, payload)
    assert decoded == values
    assert decoded == message.decode(payload, decode_choices=False, scaling=False)
    assert codec.encode(command, node, **decoded) == (message.frame_id, payload)


@settings(max_examples=600, deadline=None)
@given(st.integers(0, (1 << 29) - 1), st.binary(max_size=8), st.booleans())
def test_decoding_arbitrary_frames_raises_only_frame_error(frame_id: int, data: bytes, extended: bool) -> None:
    try:
        command, node, fields = codec.decode(frame_id, data, extended)
    except codec.FrameError as exc:
        assert isinstance(exc, ServostackError)
        return
    # whatever decodes is a DBC message and decodes there to the same values
    message = DB.get_message_by_frame_id(frame_id) if frame_id in FRAME_IDS else None
    if message is not None:
        assert fields == message.decode(data, decode_choices=False, scaling=False)
    assert codec.encode(command, node, **fields)[0] == frame_id


@pytest.mark.parametrize("bad", [
    (Command.SYNC, 1, {"Tick": 1}),                        # SYNC is broadcast only
    (Command.COMMAND, 0, {"DacCounts": 1}),                # not a broadcast command
    (Command.COMMAND, 1, {"DacCounts": 1 << 15}),          # out of int16
    (Command.FEEDBACK, 1, {"Counts": 0, "Tick": 0, "State": 7, "Fault": 0, "CommandFresh": 0}),
    (Command.HEARTBEAT, 1, {"State": 1}),                  # missing signals
])
def test_encode_rejects_invalid_frames(bad: tuple) -> None:
    command, node, values = bad
    with pytest.raises(codec.FrameError):
        codec.encode(command, node, **values)


def test_drive_fault_codes_map_onto_faultcode() -> None:
    for code in FaultCode:
        assert fault_code_from_drive(int(code)) is code
    assert fault_code_from_drive(200) is FaultCode.DRIVE_INTERNAL
