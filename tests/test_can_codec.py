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
    if signal.name in codec.ENUMERATIONS:
        return st.sampled_from(sorted(codec.ENUMERATIONS[signal.name]))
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
    (Command.FEEDBACK, 1, {"Counts": 0, "Tick": 0, "State": 7, "Fault": 0, "CommandFresh": 0,
                           "Limited": 0, "Refused": 0}),
    (Command.HEARTBEAT, 1, {"State": 1}),                  # missing signals
    (Command.HEARTBEAT, 1, {"State": 1, "FaultCode": 0, "WatchdogMs": 5, "Cause": 99, "Owner": 1}),
    (Command.WATCHDOG, 1, {"WatchdogMs": 5, "Seq": 1, "Result": 9}),
])
def test_encode_rejects_invalid_frames(bad: tuple) -> None:
    command, node, values = bad
    with pytest.raises(codec.FrameError):
        codec.encode(command, node, **values)


def test_drive_fault_codes_map_onto_faultcode() -> None:
    for code in FaultCode:
        assert fault_code_from_drive(int(code)) is code
    assert fault_code_from_drive(200) is FaultCode.DRIVE_INTERNAL


def test_estop_decodes_with_any_length_and_other_frames_need_their_dlc() -> None:
    for node in (0, 1, 63):
        for length in range(9):
            assert codec.decode(arbitration_id(node, Command.ESTOP), bytes(length)) == (Command.ESTOP, node, {})
    with pytest.raises(codec.FrameError):
        codec.decode(arbitration_id(1, Command.ESTOP), bytes(9))
    with pytest.raises(codec.FrameError):
        codec.decode(arbitration_id(1, Command.COMMAND), bytes(2))          # the v1 length


def test_dbc_scales_the_dac_signal_in_volts_and_reads_counts_signed() -> None:
    command = DB.get_message_by_name("N1_Command")
    assert command.get_signal_by_name("DacCounts").unit == "V"
    assert command.decode(command.encode({"DacCounts": -2048, "Owner": 1}, scaling=False))["DacCounts"] == -10.0
    feedback = DB.get_message_by_name("N2_Feedback")
    assert feedback.get_signal_by_name("Counts").is_signed
    raw = feedback.encode({"Counts": -5, "Tick": 1, "State": 2, "Fault": 0, "CommandFresh": 1,
                           "Limited": 0, "Refused": 0}, scaling=False)
    assert codec.FEEDBACK_RAW.unpack_from(raw)[0] == (1 << 32) - 5          # the same bytes, unsigned
    heartbeat = DB.get_message_by_name("N1_Heartbeat")
    for signal, enumeration in (("State", DriveState), ("FaultCode", FaultCode)):
        choices = heartbeat.get_signal_by_name(signal).choices
        assert {int(k): str(v) for k, v in choices.items()} == {int(e): e.name for e in enumeration}
