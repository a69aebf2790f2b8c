"""PX4 facts we rely on: custom modes, SET_POSITION_TARGET type masks, parameters.

Sources: PX4-Autopilot ``src/modules/commander/px4_custom_mode.h`` (modes), ``src/modules/mavlink/mavlink_receiver.cpp``
(type masks, frames), the parameter reference (COM_OF_LOSS_T, COM_OBL_RC_ACT, EKF2_EV_CTRL).
HEARTBEAT ``custom_mode = main << 16 | sub << 24``; ``base_mode & 0x80`` = armed; autopilot 12 = PX4.
"""

from __future__ import annotations

import enum

MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_QUADROTOR = 2
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 3, 4
MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_NED = 1, 8
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_NAV_LAND = 21
MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 0, 1, 2, 3, 4
MAV_ESTIMATOR_TYPE_VISION = 2
MAV_FRAME_LOCAL_FRD = 20
MAV_LANDED_STATE_ON_GROUND, MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_TAKEOFF, MAV_LANDED_STATE_LANDING = 1, 2, 3, 4

# SET_POSITION_TARGET_LOCAL_NED type_mask: set bits *ignore* fields.
IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SET = 512
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048
IGNORE_POSITION = IGNORE_PX | IGNORE_PY | IGNORE_PZ
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ
#: Position, velocity, acceleration and yaw (yaw rate ignored).
MASK_POS_VEL_ACC_YAW = IGNORE_YAW_RATE
#: Every field, yaw rate included.
MASK_ALL = 0
#: Position and yaw only (a hold setpoint).
MASK_POS_YAW = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW_RATE

# SET_ATTITUDE_TARGET type_mask.
ATT_IGNORE_ROLL_RATE, ATT_IGNORE_PITCH_RATE, ATT_IGNORE_YAW_RATE = 1, 2, 4
ATT_IGNORE_THRUST, ATT_IGNORE_ATTITUDE = 64, 128
ATT_IGNORE_RATES = 7


class MainMode(enum.IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(enum.IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT custom_mode of a PX4 main/sub mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(cm: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT custom_mode."""
    return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF


def mode_name(cm: int) -> str:
    main, sub = decode_custom_mode(cm)
    try:
        name = MainMode(main).name
    except ValueError:
        return f"UNKNOWN({main},{sub})"
    if main == MainMode.AUTO:
        try:
            return f"AUTO.{AutoSubMode(sub).name}"
        except ValueError:
            return f"AUTO({sub})"
    return name


OFFBOARD = custom_mode(MainMode.OFFBOARD)
POSCTL = custom_mode(MainMode.POSCTL)
HOLD = custom_mode(MainMode.AUTO, AutoSubMode.LOITER)
LAND = custom_mode(MainMode.AUTO, AutoSubMode.LAND)

#: COM_OBL_RC_ACT values (action after offboard loss).
OFFBOARD_LOSS_ACTIONS = {0: "position", 1: "altitude", 2: "stabilized", 3: "return", 4: "land", 5: "hold", 6: "terminate", 7: "disarm"}


def request_offboard(set_mode, stream_for, attempts: int, stream_s: float, event=None) -> tuple[int | None, int]:
    """Switch to OFFBOARD as PX4 wants it: stream the first setpoint for ``stream_s`` (``stream_for(seconds)`` keeps
    the stream alive meanwhile), ask (``set_mode(OFFBOARD)`` → COMMAND_ACK result or None), and after a refusal stream
    ``stream_s`` more and ask again, ``attempts`` requests in all — PX4's offboard-signal check refuses until it has
    seen the stream long enough, which a slow link or a loaded companion computer can delay past the first request.
    ``event(text)`` hears of each refusal that is retried. No answer at all is not retried (nobody is listening).
    Returns (the last result, the attempts made)."""
    res = None
    for attempt in range(1, attempts + 1):
        stream_for(stream_s)
        res = set_mode(OFFBOARD)
        if res == MAV_RESULT_ACCEPTED or res is None or attempt >= attempts:
            return res, attempt
        if event is not None:
            event(f"OFFBOARD refused (COMMAND_ACK {res}); streaming {stream_s:g} s more, attempt {attempt + 1} of {attempts}")
    return res, attempts
