"""The CiA 402 (IEC 61800-7-201) device-control table, shared by the master and the drive emulator.

One source of truth for both sides of the link: the statusword patterns of the eight states
(:func:`decode_state`), the statusword a drive shows in each state (:func:`statusword_for`), the
controlword commands (:func:`decode_command`), the state transitions they cause
(:func:`next_state`), the controlword a master sends to walk towards a target state
(:func:`controlword_towards`), the modes of operation, the EMCY error codes and the SDO abort codes
this project uses. Pure Python, no IO, no clock.

Statusword (0x6041) bits::

    0 ready to switch on   1 switched on   2 operation enabled   3 fault
    4 voltage enabled      5 quick stop    6 switch on disabled  7 warning
    9 remote              10 target reached  11 internal limit active
    12, 13 mode specific (CSx: 12 = drive follows the command value, 13 = following error)

Controlword (0x6040) bits: 0 switch on, 1 enable voltage, 2 quick stop (active low),
3 enable operation, 7 fault reset (acts on its 0 -> 1 edge), 8 halt.
"""

from __future__ import annotations

from enum import IntEnum

# ---------------------------------------------------------------------------------------------
# Object indices used by both sides.

OD_ERROR_REGISTER = 0x1001
OD_PREDEFINED_ERROR_FIELD = 0x1003
OD_COB_ID_SYNC = 0x1005
OD_DEVICE_NAME = 0x1008
OD_COB_ID_EMCY = 0x1014
OD_CONSUMER_HEARTBEAT = 0x1016
OD_PRODUCER_HEARTBEAT = 0x1017
OD_IDENTITY = 0x1018
OD_RPDO_COMM = 0x1400      # + n - 1, n = 1..4
OD_RPDO_MAP = 0x1600
OD_TPDO_COMM = 0x1800
OD_TPDO_MAP = 0x1A00
OD_ERROR_CODE = 0x603F
OD_CONTROLWORD = 0x6040
OD_STATUSWORD = 0x6041
OD_MODES_OF_OPERATION = 0x6060
OD_MODES_DISPLAY = 0x6061
OD_POSITION_ACTUAL = 0x6064
OD_FOLLOWING_ERROR_WINDOW = 0x6065
OD_VELOCITY_ACTUAL = 0x606C
OD_TARGET_TORQUE = 0x6071
OD_MAX_TORQUE = 0x6072
OD_TORQUE_DEMAND = 0x6074
OD_MOTOR_RATED_TORQUE = 0x6076
OD_TORQUE_ACTUAL = 0x6077
OD_SOFTWARE_POSITION_LIMIT = 0x607D
OD_TORQUE_SLOPE = 0x6087
OD_INTERPOLATION_PERIOD = 0x60C2
OD_FOLLOWING_ERROR_ACTUAL = 0x60F4
OD_TARGET_VELOCITY = 0x60FF
OD_SUPPORTED_DRIVE_MODES = 0x6502

# ---------------------------------------------------------------------------------------------
# States and statusword.


class State(IntEnum):
    """The eight states of the CiA 402 power drive system finite state automaton."""

    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


SW_READY_TO_SWITCH_ON = 0x0001
SW_SWITCHED_ON = 0x0002
SW_OPERATION_ENABLED = 0x0004
SW_FAULT = 0x0008
SW_VOLTAGE_ENABLED = 0x0010
SW_QUICK_STOP = 0x0020
SW_SWITCH_ON_DISABLED = 0x0040
SW_WARNING = 0x0080
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400
SW_INTERNAL_LIMIT = 0x0800
SW_FOLLOWS_COMMAND = 0x1000   # CSP/CSV/CST: drive follows the command value
SW_FOLLOWING_ERROR = 0x2000   # CSP/CSV

#: (mask, value, state): the statusword patterns of CiA 402 (bit 4 and bits 7..15 are "x").
STATE_PATTERNS: tuple[tuple[int, int, State], ...] = (
    (0x004F, 0x0000, State.NOT_READY_TO_SWITCH_ON),
    (0x004F, 0x0040, State.SWITCH_ON_DISABLED),
    (0x006F, 0x0021, State.READY_TO_SWITCH_ON),
    (0x006F, 0x0023, State.SWITCHED_ON),
    (0x006F, 0x0027, State.OPERATION_ENABLED),
    (0x006F, 0x0007, State.QUICK_STOP_ACTIVE),
    (0x004F, 0x000F, State.FAULT_REACTION_ACTIVE),
    (0x004F, 0x0008, State.FAULT),
)

#: The state bits (0, 1, 2, 3, 5, 6) a drive shows in each state. Voltage-enabled (bit 4) is added
#: by :func:`statusword_for` where the power stage is on.
_STATE_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021,
    State.SWITCHED_ON: 0x0023,
    State.OPERATION_ENABLED: 0x0027,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}

#: States in which the power stage is on (statusword bit 4, "voltage enabled").
VOLTAGE_STATES = frozenset({State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                            State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                            State.FAULT_REACTION_ACTIVE})
#: States in which the drive produces torque on its own command (quick stop brakes on its own).
TORQUE_STATES = frozenset({State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE})


def decode_state(statusword: int) -> State | None:
    """The state a statusword shows, or None if it matches no CiA 402 pattern (0x0050, ...)."""
    for mask, value, state in STATE_PATTERNS:
        if statusword & mask == value:
            return state
    return None


def statusword_for(state: State, extra: int = 0) -> int:
    """The statusword a drive shows in ``state``: its state bits, bit 4 where the power stage is
    on, plus ``extra`` (remote, target reached, warning, ...). State bits in ``extra`` are
    ignored, so the result always decodes back to ``state``."""
    sw = _STATE_BITS[state] | (extra & ~0x006F)
    if state in VOLTAGE_STATES:
        sw |= SW_VOLTAGE_ENABLED
    else:
        sw &= ~SW_VOLTAGE_ENABLED
    return sw & 0xFFFF


def state_name(statusword: int) -> str:
    """A readable name for a statusword, e.g. ``"0x0637 OPERATION_ENABLED"``."""
    st = decode_state(statusword)
    return f"0x{statusword:04X} {st.name if st is not None else 'UNKNOWN'}"


# ---------------------------------------------------------------------------------------------
# Controlword and commands.

CW_SWITCH_ON = 0x0001
CW_ENABLE_VOLTAGE = 0x0002
CW_QUICK_STOP_BIT = 0x0004     # active low: 0 requests a quick stop
CW_ENABLE_OPERATION = 0x0008
CW_FAULT_RESET_BIT = 0x0080
CW_HALT = 0x0100

#: The controlwords a master sends (bits 4..6 and 9..15 zero).
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON_CMD = 0x0007
CW_DISABLE_OPERATION = 0x0007
CW_ENABLE_OPERATION_CMD = 0x000F
CW_FAULT_RESET = 0x0080


class Command(IntEnum):
    """A controlword's device-control command (fault reset is the 0 -> 1 edge of bit 7)."""

    DISABLE_VOLTAGE = 0      # xxxx xx0x  transitions 7, 9, 10, 12
    QUICK_STOP = 1           # xxxx x01x  transitions 7, 10, 11
    SHUTDOWN = 2             # xxxx x110  transitions 2, 6, 8
    SWITCH_ON = 3            # xxxx 0111  transition 3; also "disable operation", transition 5
    ENABLE_OPERATION = 4     # xxxx 1111  transitions 4, 16 (and 3 + 4 from ready to switch on)
    FAULT_RESET = 5          # bit 7 rising edge  transition 15


def decode_command(controlword: int, previous: int | None = None) -> Command:
    """The command of ``controlword``. ``previous`` is the controlword before it: bit 7 counts as a
    fault reset only on its 0 -> 1 edge (with ``previous`` None, bit 7 set counts as a reset).
    Bit 7 held high after the edge is ignored and the low bits decide."""
    if controlword & CW_FAULT_RESET_BIT and (previous is None
                                             or not previous & CW_FAULT_RESET_BIT):
        return Command.FAULT_RESET
    if not controlword & CW_ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not controlword & CW_QUICK_STOP_BIT:
        return Command.QUICK_STOP
    if not controlword & CW_SWITCH_ON:
        return Command.SHUTDOWN
    if not controlword & CW_ENABLE_OPERATION:
        return Command.SWITCH_ON
    return Command.ENABLE_OPERATION


_S = State
_C = Command
#: (state, command) -> next state, for the transitions a controlword causes. Pairs not listed
#: leave the state unchanged. The automatic transitions (0/1 after power-up, 12 at the end of a
#: quick stop, 13/14 on a fault) are the drive's own and not in this table.
TRANSITIONS: dict[tuple[State, Command], State] = {
    (_S.SWITCH_ON_DISABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,                 # 2
    (_S.READY_TO_SWITCH_ON, _C.SWITCH_ON): _S.SWITCHED_ON,                       # 3
    (_S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,          # 3 + 4
    (_S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,          # 7
    (_S.READY_TO_SWITCH_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,               # 7
    (_S.SWITCHED_ON, _C.ENABLE_OPERATION): _S.OPERATION_ENABLED,                 # 4
    (_S.SWITCHED_ON, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,                        # 6
    (_S.SWITCHED_ON, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,                 # 10
    (_S.SWITCHED_ON, _C.QUICK_STOP): _S.SWITCH_ON_DISABLED,                      # 10
    (_S.OPERATION_ENABLED, _C.SWITCH_ON): _S.SWITCHED_ON,                        # 5
    (_S.OPERATION_ENABLED, _C.SHUTDOWN): _S.READY_TO_SWITCH_ON,                  # 8
    (_S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,           # 9
    (_S.OPERATION_ENABLED, _C.QUICK_STOP): _S.QUICK_STOP_ACTIVE,                 # 11
    (_S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE): _S.SWITCH_ON_DISABLED,           # 12
    (_S.FAULT, _C.FAULT_RESET): _S.SWITCH_ON_DISABLED,                           # 15
}
del _S, _C


def next_state(state: State, command: Command) -> State:
    """The state after ``command`` in ``state`` (unchanged where the command does not apply)."""
    return TRANSITIONS.get((state, command), state)


def controlword_towards(state: State | None, target: State = State.OPERATION_ENABLED) -> int:
    """The controlword that moves a drive in ``state`` one transition towards ``target``
    (OPERATION_ENABLED, SWITCHED_ON, READY_TO_SWITCH_ON or SWITCH_ON_DISABLED).

    A master calls this every cycle with the decoded statusword until the state is the target. In
    FAULT it answers CW_FAULT_RESET: the master must send a controlword without bit 7 first (for
    example CW_DISABLE_VOLTAGE), since only the 0 -> 1 edge resets. In states a master cannot leave
    by command (not ready, fault reaction) it answers CW_DISABLE_VOLTAGE.
    """
    if target not in _LADDER:
        raise ValueError(f"not a target a master can command: {target!r}")
    if state is None or state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
        return CW_DISABLE_VOLTAGE
    if state is State.FAULT:
        return CW_FAULT_RESET
    if state is State.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE
    here, goal = _LADDER.index(state), _LADDER.index(target)
    if here == goal:
        return _HOLD[state]
    if here < goal:
        return _UP[state]
    return _HOLD[_LADDER[goal]] if goal > 0 else CW_DISABLE_VOLTAGE


_LADDER = (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
           State.OPERATION_ENABLED)
#: The controlword that keeps each ladder state.
_HOLD = {State.SWITCH_ON_DISABLED: CW_DISABLE_VOLTAGE, State.READY_TO_SWITCH_ON: CW_SHUTDOWN,
         State.SWITCHED_ON: CW_SWITCH_ON_CMD, State.OPERATION_ENABLED: CW_ENABLE_OPERATION_CMD}
#: The controlword that climbs one rung from each ladder state.
_UP = {State.SWITCH_ON_DISABLED: CW_SHUTDOWN, State.READY_TO_SWITCH_ON: CW_SWITCH_ON_CMD,
       State.SWITCHED_ON: CW_ENABLE_OPERATION_CMD}

# ---------------------------------------------------------------------------------------------
# Modes of operation (0x6060 / 0x6061).


class Mode(IntEnum):
    NO_MODE = 0
    PROFILE_POSITION = 1
    VELOCITY = 2
    PROFILE_VELOCITY = 3
    PROFILE_TORQUE = 4
    HOMING = 6
    INTERPOLATED_POSITION = 7
    CYCLIC_SYNC_POSITION = 8
    CYCLIC_SYNC_VELOCITY = 9
    CYCLIC_SYNC_TORQUE = 10


MODE_PROFILE_TORQUE = Mode.PROFILE_TORQUE
MODE_CSV = Mode.CYCLIC_SYNC_VELOCITY
MODE_CST = Mode.CYCLIC_SYNC_TORQUE
#: The modes the emulated drive supports.
EMULATOR_MODES = frozenset({Mode.PROFILE_TORQUE, Mode.CYCLIC_SYNC_VELOCITY,
                            Mode.CYCLIC_SYNC_TORQUE})


def supported_modes_bits(modes: frozenset[Mode] | set[Mode]) -> int:
    """0x6502 supported drive modes: bit 0 pp, 1 vl, 2 pv, 3 tq, 5 hm, 6 ip, 7 csp, 8 csv, 9 cst."""
    bit = {Mode.PROFILE_POSITION: 0, Mode.VELOCITY: 1, Mode.PROFILE_VELOCITY: 2,
           Mode.PROFILE_TORQUE: 3, Mode.HOMING: 5, Mode.INTERPOLATED_POSITION: 6,
           Mode.CYCLIC_SYNC_POSITION: 7, Mode.CYCLIC_SYNC_VELOCITY: 8,
           Mode.CYCLIC_SYNC_TORQUE: 9}
    out = 0
    for m in modes:
        if m in bit:
            out |= 1 << bit[m]
    return out


# ---------------------------------------------------------------------------------------------
# EMCY error codes (CiA 301 / CiA 402 error code list) and the error register (0x1001).

EMCY_NO_ERROR = 0x0000            # error reset or no error (sent after a fault reset)
EMCY_GENERIC = 0x1000
EMCY_EXCESS_TORQUE = 0x8311       # torque control: excess torque (over-torque watchdog)
EMCY_HEARTBEAT = 0x8130           # life guard error or heartbeat error (consumer timeout)
EMCY_COMMUNICATION = 0x8100       # communication, generic
EMCY_PDO_LENGTH = 0x8210          # PDO not processed due to length error
EMCY_RPDO_TIMEOUT = 0x8250        # RPDO timeout
EMCY_SYNC_TIMEOUT = 0x8700        # sync controller: SYNC lost
EMCY_FOLLOWING_ERROR = 0x8611     # positioning controller: following error
EMCY_POSITION_LIMIT = 0x8612      # positioning controller: reference limit (software/hard limit)

EMCY_NAMES: dict[int, str] = {
    EMCY_NO_ERROR: "no error",
    EMCY_GENERIC: "generic error",
    EMCY_EXCESS_TORQUE: "excess torque",
    EMCY_HEARTBEAT: "heartbeat consumer timeout",
    EMCY_COMMUNICATION: "communication error",
    EMCY_PDO_LENGTH: "PDO length error",
    EMCY_RPDO_TIMEOUT: "RPDO timeout",
    EMCY_SYNC_TIMEOUT: "SYNC timeout",
    EMCY_FOLLOWING_ERROR: "following error",
    EMCY_POSITION_LIMIT: "position limit",
}

ERR_REG_GENERIC = 0x01
ERR_REG_CURRENT = 0x02
ERR_REG_VOLTAGE = 0x04
ERR_REG_TEMPERATURE = 0x08
ERR_REG_COMMUNICATION = 0x10
ERR_REG_PROFILE = 0x20            # device profile specific
ERR_REG_MANUFACTURER = 0x80


def error_register_for(code: int) -> int:
    """The error register bits (0x1001) that an active error ``code`` sets (generic always)."""
    if code == EMCY_NO_ERROR:
        return 0
    reg = ERR_REG_GENERIC
    group = code >> 12
    if group == 0x2:
        reg |= ERR_REG_CURRENT
    elif group == 0x3:
        reg |= ERR_REG_VOLTAGE
    elif group == 0x4:
        reg |= ERR_REG_TEMPERATURE
    elif code >> 8 in (0x81, 0x82):
        reg |= ERR_REG_COMMUNICATION
    elif group == 0x8:
        reg |= ERR_REG_PROFILE
    elif group == 0xF:
        reg |= ERR_REG_MANUFACTURER
    return reg


def emcy_name(code: int) -> str:
    return EMCY_NAMES.get(code, f"error 0x{code:04X}")


def emcy_text(node: int, code: int, register: int) -> str:
    """The master's one line for an EMCY frame (run.json events, the monitor's log)."""
    return f"node {node}: EMCY 0x{code:04X} ({emcy_name(code)}), error register 0x{register:02X}"


# ---------------------------------------------------------------------------------------------
# SDO abort codes (CiA 301, 7.2.4.3.17).

SDO_TOGGLE_BIT = 0x05030000
SDO_TIMEOUT = 0x05040000
SDO_INVALID_COMMAND = 0x05040001
SDO_OUT_OF_MEMORY = 0x05040005
SDO_UNSUPPORTED_ACCESS = 0x06010000
SDO_WRITE_ONLY = 0x06010001
SDO_READ_ONLY = 0x06010002
SDO_NO_OBJECT = 0x06020000
SDO_NOT_MAPPABLE = 0x06040041
SDO_PDO_LENGTH = 0x06040042
SDO_PARAM_INCOMPATIBLE = 0x06040043
SDO_INTERNAL_INCOMPATIBLE = 0x06040047
SDO_HARDWARE = 0x06060000
SDO_WRONG_LENGTH = 0x06070010
SDO_TOO_LONG = 0x06070012
SDO_TOO_SHORT = 0x06070013
SDO_NO_SUBINDEX = 0x06090011
SDO_VALUE_RANGE = 0x06090030
SDO_VALUE_TOO_HIGH = 0x06090031
SDO_VALUE_TOO_LOW = 0x06090032
SDO_GENERAL = 0x08000000
SDO_CANNOT_STORE = 0x08000020
SDO_LOCAL_CONTROL = 0x08000021
SDO_DEVICE_STATE = 0x08000022

SDO_ABORT_NAMES: dict[int, str] = {
    SDO_TOGGLE_BIT: "toggle bit not alternated",
    SDO_TIMEOUT: "SDO protocol timed out",
    SDO_INVALID_COMMAND: "client/server command specifier not valid or unknown",
    SDO_OUT_OF_MEMORY: "out of memory",
    SDO_UNSUPPORTED_ACCESS: "unsupported access to an object",
    SDO_WRITE_ONLY: "attempt to read a write only object",
    SDO_READ_ONLY: "attempt to write a read only object",
    SDO_NO_OBJECT: "object does not exist in the object dictionary",
    SDO_NOT_MAPPABLE: "object cannot be mapped to the PDO",
    SDO_PDO_LENGTH: "number and length of mapped objects would exceed the PDO length",
    SDO_PARAM_INCOMPATIBLE: "general parameter incompatibility",
    SDO_INTERNAL_INCOMPATIBLE: "general internal incompatibility in the device",
    SDO_HARDWARE: "access failed due to a hardware error",
    SDO_WRONG_LENGTH: "data type does not match, length of service parameter does not match",
    SDO_TOO_LONG: "data type does not match, length of service parameter too high",
    SDO_TOO_SHORT: "data type does not match, length of service parameter too low",
    SDO_NO_SUBINDEX: "sub-index does not exist",
    SDO_VALUE_RANGE: "invalid value for parameter (download only)",
    SDO_VALUE_TOO_HIGH: "value of parameter written too high",
    SDO_VALUE_TOO_LOW: "value of parameter written too low",
    SDO_GENERAL: "general error",
    SDO_CANNOT_STORE: "data cannot be transferred or stored to the application",
    SDO_LOCAL_CONTROL: "data cannot be transferred or stored because of local control",
    SDO_DEVICE_STATE: "data cannot be transferred or stored because of the present device state",
}


def sdo_abort_name(code: int) -> str:
    return SDO_ABORT_NAMES.get(code, f"abort 0x{code:08X}")


# ---------------------------------------------------------------------------------------------
# CiA 301 communication objects (function codes of the pre-defined connection set).

COB_NMT = 0x000
COB_SYNC = 0x080
COB_EMCY = 0x080          # + node id
COB_TPDO = (0x180, 0x280, 0x380, 0x480)   # + node id
COB_RPDO = (0x200, 0x300, 0x400, 0x500)   # + node id
COB_SDO_TX = 0x580        # server -> client, + node id
COB_SDO_RX = 0x600        # client -> server, + node id
COB_HEARTBEAT = 0x700     # + node id

NMT_START = 0x01
NMT_STOP = 0x02
NMT_PRE_OPERATIONAL = 0x80
NMT_RESET_NODE = 0x81
NMT_RESET_COMMUNICATION = 0x82

#: Heartbeat / boot-up states (the data byte of 0x700 + id).
HB_BOOTUP = 0x00
HB_STOPPED = 0x04
HB_OPERATIONAL = 0x05
HB_PRE_OPERATIONAL = 0x7F

PDO_COB_INVALID = 0x80000000    # COB-ID bit 31: the PDO does not exist / is not valid
PDO_COB_NO_RTR = 0x40000000     # COB-ID bit 30 (TPDO): no RTR allowed
PDO_TYPE_SYNC_ACYCLIC = 0
PDO_TYPE_SYNC_MAX = 240
PDO_TYPE_EVENT_MANUFACTURER = 254
PDO_TYPE_EVENT_PROFILE = 255


def pdo_mapping_entry(index: int, subindex: int, bits: int) -> int:
    """A PDO mapping entry (0x16xx/0x1Axx sub 1..8): index << 16 | subindex << 8 | bits."""
    return (index & 0xFFFF) << 16 | (subindex & 0xFF) << 8 | (bits & 0xFF)


def split_mapping_entry(entry: int) -> tuple[int, int, int]:
    """(index, subindex, bits) of a PDO mapping entry."""
    return entry >> 16 & 0xFFFF, entry >> 8 & 0xFF, entry & 0xFF
