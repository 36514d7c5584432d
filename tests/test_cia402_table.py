"""The shared CiA 402 table (stewart_hil.cia402), exhaustively: every statusword, every
controlword, every (state, command) pair, against references written from the standard's bit
patterns (IEC 61800-7-201 tables), not from the module's own masks."""

from __future__ import annotations

import itertools

import pytest

from stewart_hil import cia402
from stewart_hil.cia402 import Command, State

# The statusword patterns exactly as the standard prints them (bit 15 first).
SW_TABLE = {
    State.NOT_READY_TO_SWITCH_ON: "xxxx xxxx x0xx 0000",
    State.SWITCH_ON_DISABLED: "xxxx xxxx x1xx 0000",
    State.READY_TO_SWITCH_ON: "xxxx xxxx x01x 0001",
    State.SWITCHED_ON: "xxxx xxxx x01x 0011",
    State.OPERATION_ENABLED: "xxxx xxxx x01x 0111",
    State.QUICK_STOP_ACTIVE: "xxxx xxxx x00x 0111",
    State.FAULT_REACTION_ACTIVE: "xxxx xxxx x0xx 1111",
    State.FAULT: "xxxx xxxx x0xx 1000",
}
# The controlword commands (bits 7, 3, 2, 1, 0 as printed; fault reset is the 0 -> 1 edge).
CW_TABLE = {
    Command.SHUTDOWN: "0xxx x110",
    Command.SWITCH_ON: "0xxx 0111",
    Command.ENABLE_OPERATION: "0xxx 1111",
    Command.DISABLE_VOLTAGE: "0xxx xx0x",
    Command.QUICK_STOP: "0xxx x01x",
}


def _matches(word: int, pattern: str) -> bool:
    bits = pattern.replace(" ", "")
    for i, ch in enumerate(reversed(bits)):
        if ch != "x" and ((word >> i) & 1) != int(ch):
            return False
    return True


def _ref_state(sw: int) -> State | None:
    hits = [s for s, p in SW_TABLE.items() if _matches(sw, p)]
    assert len(hits) <= 1, f"patterns overlap for 0x{sw:04X}: {hits}"
    return hits[0] if hits else None


def _ref_command(cw: int) -> Command:
    """Low byte per the table; when several match (x bits), the standard's precedence is
    disable voltage > quick stop > shutdown > switch on / enable operation."""
    low = cw & 0x7F   # bit 7 handled by the caller
    for cmd in (Command.DISABLE_VOLTAGE, Command.QUICK_STOP, Command.SHUTDOWN,
                Command.SWITCH_ON, Command.ENABLE_OPERATION):
        if _matches(low, CW_TABLE[cmd]):
            return cmd
    raise AssertionError(f"no command for 0x{cw:04X}")


def test_decode_state_every_statusword() -> None:
    counts = {s: 0 for s in State}
    none = 0
    for sw in range(0x10000):
        got = cia402.decode_state(sw)
        want = _ref_state(sw)
        assert got is want, f"0x{sw:04X}: {got} != {want}"
        if got is None:
            none += 1
        else:
            counts[got] += 1
    # the patterns with 9 free bits match 512 words each, those with 10 free bits 1024
    assert counts[State.SWITCH_ON_DISABLED] == 2 ** 11
    assert counts[State.OPERATION_ENABLED] == 2 ** 10
    assert none > 0      # e.g. 0x0001 matches no state: a master must treat it as unknown
    assert cia402.decode_state(0x0001) is None


@pytest.mark.parametrize("state", list(State))
def test_statusword_for_round_trips_with_every_extra(state: State) -> None:
    for extra in range(0, 0x10000, 7):       # 9363 extras, state bits in them ignored
        sw = cia402.statusword_for(state, extra)
        assert cia402.decode_state(sw) is state, f"{state} extra 0x{extra:04X} -> 0x{sw:04X}"
        assert sw & ~0x007F == extra & ~0x007F, "extra bits above bit 6 pass through"
        assert bool(sw & cia402.SW_VOLTAGE_ENABLED) == (state in cia402.VOLTAGE_STATES)


def test_statusword_for_known_words() -> None:
    assert cia402.statusword_for(State.SWITCH_ON_DISABLED) == 0x0040
    assert cia402.statusword_for(State.READY_TO_SWITCH_ON) == 0x0031
    assert cia402.statusword_for(State.SWITCHED_ON) == 0x0033
    assert cia402.statusword_for(State.OPERATION_ENABLED) == 0x0037
    assert cia402.statusword_for(State.QUICK_STOP_ACTIVE) == 0x0017
    assert cia402.statusword_for(State.FAULT_REACTION_ACTIVE) == 0x001F
    assert cia402.statusword_for(State.FAULT) == 0x0008
    assert cia402.statusword_for(State.OPERATION_ENABLED, cia402.SW_REMOTE) == 0x0237
    assert cia402.state_name(0x0237) == "0x0237 OPERATION_ENABLED"
    assert cia402.state_name(0x0001) == "0x0001 UNKNOWN"


def test_decode_command_every_controlword_and_previous_bit7() -> None:
    for cw in range(0x10000):
        for prev in (None, 0x0000, 0x0080):
            got = cia402.decode_command(cw, prev)
            edge = bool(cw & 0x80) and (prev is None or not prev & 0x80)
            want = Command.FAULT_RESET if edge else _ref_command(cw)
            assert got is want, f"cw 0x{cw:04X} prev {prev}: {got} != {want}"


def test_controlword_constants_decode_to_their_commands() -> None:
    assert cia402.decode_command(cia402.CW_SHUTDOWN, 0) is Command.SHUTDOWN
    assert cia402.decode_command(cia402.CW_SWITCH_ON_CMD, 0) is Command.SWITCH_ON
    assert cia402.decode_command(cia402.CW_DISABLE_OPERATION, 0) is Command.SWITCH_ON
    assert cia402.decode_command(cia402.CW_ENABLE_OPERATION_CMD, 0) is Command.ENABLE_OPERATION
    assert cia402.decode_command(cia402.CW_DISABLE_VOLTAGE, 0) is Command.DISABLE_VOLTAGE
    assert cia402.decode_command(cia402.CW_QUICK_STOP, 0) is Command.QUICK_STOP
    assert cia402.decode_command(cia402.CW_FAULT_RESET, 0) is Command.FAULT_RESET
    assert cia402.decode_command(cia402.CW_FAULT_RESET, cia402.CW_FAULT_RESET) \
        is Command.DISABLE_VOLTAGE


# The transition table of the standard, written out (state, command) -> state; everything not
# listed keeps the state.
EXPECTED = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,          # 2
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): State.SWITCHED_ON,                # 3
    (State.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,   # 3+4
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): State.OPERATION_ENABLED,          # 4
    (State.OPERATION_ENABLED, Command.SWITCH_ON): State.SWITCHED_ON,                 # 5
    (State.SWITCHED_ON, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,                 # 6
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,   # 7
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,        # 7
    (State.OPERATION_ENABLED, Command.SHUTDOWN): State.READY_TO_SWITCH_ON,           # 8
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,    # 9
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,          # 10
    (State.SWITCHED_ON, Command.QUICK_STOP): State.SWITCH_ON_DISABLED,               # 10
    (State.OPERATION_ENABLED, Command.QUICK_STOP): State.QUICK_STOP_ACTIVE,          # 11
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): State.SWITCH_ON_DISABLED,    # 12
    (State.FAULT, Command.FAULT_RESET): State.SWITCH_ON_DISABLED,                    # 15
}


@pytest.mark.parametrize("state,command", list(itertools.product(State, Command)))
def test_next_state_every_pair(state: State, command: Command) -> None:
    assert cia402.next_state(state, command) is EXPECTED.get((state, command), state)


def test_no_command_leaves_fault_except_reset() -> None:
    for cmd in Command:
        if cmd is not Command.FAULT_RESET:
            assert cia402.next_state(State.FAULT, cmd) is State.FAULT


TARGETS = [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
           State.OPERATION_ENABLED]


@pytest.mark.parametrize("start,target", list(itertools.product(State, TARGETS)))
def test_controlword_towards_reaches_every_target(start: State, target: State) -> None:
    """A master following controlword_towards on a drive that obeys the table reaches the target
    from any state (automatic transitions modelled: not ready -> switch on disabled, fault
    reaction -> fault, quick stop active -> switch on disabled on disable voltage)."""
    state, prev = start, 0
    for _ in range(8):
        if state is target:
            break
        cw = cia402.controlword_towards(state, target)
        if cw == cia402.CW_FAULT_RESET and prev & 0x80:
            prev = cia402.CW_DISABLE_VOLTAGE       # the master drops bit 7 first
        cmd = cia402.decode_command(cw, prev)
        prev = cw
        if state is State.NOT_READY_TO_SWITCH_ON:
            state = State.SWITCH_ON_DISABLED
        elif state is State.FAULT_REACTION_ACTIVE:
            state = State.FAULT
        else:
            state = cia402.next_state(state, cmd)
    assert state is target, f"{start.name} -> {target.name} stuck in {state.name}"
    # and the word to hold the target keeps it there
    hold = cia402.decode_command(cia402.controlword_towards(target, target), prev)
    assert cia402.next_state(target, hold) is target


def test_controlword_towards_refuses_unreachable_targets() -> None:
    with pytest.raises(ValueError):
        cia402.controlword_towards(State.SWITCHED_ON, State.FAULT)


def test_error_register_and_names() -> None:
    assert cia402.error_register_for(cia402.EMCY_NO_ERROR) == 0
    assert cia402.error_register_for(0x2310) == cia402.ERR_REG_GENERIC | cia402.ERR_REG_CURRENT
    assert cia402.error_register_for(0x3210) == cia402.ERR_REG_GENERIC | cia402.ERR_REG_VOLTAGE
    assert cia402.error_register_for(0x4210) == (cia402.ERR_REG_GENERIC
                                                 | cia402.ERR_REG_TEMPERATURE)
    assert cia402.error_register_for(cia402.EMCY_HEARTBEAT) == 0x11
    assert cia402.error_register_for(cia402.EMCY_RPDO_TIMEOUT) == 0x11
    assert cia402.error_register_for(cia402.EMCY_SYNC_TIMEOUT) == 0x21
    assert cia402.error_register_for(cia402.EMCY_EXCESS_TORQUE) == 0x21
    assert cia402.error_register_for(0xFF01) == 0x81
    assert cia402.error_register_for(0x5530) == 0x01
    for code in cia402.EMCY_NAMES:
        assert cia402.emcy_name(code) == cia402.EMCY_NAMES[code]
    assert cia402.emcy_name(0x1234) == "error 0x1234"
    assert cia402.sdo_abort_name(cia402.SDO_VALUE_RANGE).startswith("invalid value")
    assert cia402.sdo_abort_name(0x12345678) == "abort 0x12345678"


def test_sdo_abort_codes_are_the_standard_numbers() -> None:
    assert cia402.SDO_NO_OBJECT == 0x06020000
    assert cia402.SDO_WRONG_LENGTH == 0x06070010
    assert cia402.SDO_READ_ONLY == 0x06010002
    assert cia402.SDO_VALUE_RANGE == 0x06090030
    assert cia402.SDO_NO_SUBINDEX == 0x06090011
    assert cia402.SDO_INVALID_COMMAND == 0x05040001
    assert cia402.SDO_DEVICE_STATE == 0x08000022
    assert len(set(cia402.SDO_ABORT_NAMES)) == len(cia402.SDO_ABORT_NAMES)


def test_modes_and_mapping_helpers() -> None:
    assert cia402.supported_modes_bits(cia402.EMULATOR_MODES) == 0x308
    assert cia402.supported_modes_bits({cia402.Mode.CYCLIC_SYNC_POSITION}) == 0x80
    for index, sub, bits in [(0x6071, 0, 16), (0x6064, 0, 32), (0x2000, 4, 32), (0xFFFF, 255, 8)]:
        e = cia402.pdo_mapping_entry(index, sub, bits)
        assert cia402.split_mapping_entry(e) == (index, sub, bits)
    assert cia402.pdo_mapping_entry(0x6071, 0, 16) == 0x60710010
