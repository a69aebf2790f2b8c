"""PX4 parameters the docs name, with where PX4 defines them (PX4-Autopilot sources, release/1.14–1.15, the
project's SITL being v1.15.4; the SIL vehicle's own table is :data:`sim.sitl.params.PX4_PARAMS`).

``tests/cli/test_readme_px4_names.py`` checks every PX4 name in README.md and docs/*.md against this table, the SIL
vehicle's, and pymavlink's MAVLink enums and messages, so a name PX4 does not have cannot enter the docs.
"""

from __future__ import annotations

#: name -> (PX4-Autopilot file that defines it, what the docs rely on)
DOCUMENTED_PX4_PARAMS: dict[str, tuple[str, str]] = {
    "COM_OF_LOSS_T": ("src/modules/commander/commander_params.c", "FLOAT s, default 1.0, 0-60"),
    "COM_OBL_RC_ACT": ("src/modules/commander/commander_params.c",
                       "0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    "COM_RC_IN_MODE": ("src/modules/commander/commander_params.c", "INT32 0-4; 4: no RC (manual control disabled)"),
    "COM_RCL_EXCEPT": ("src/modules/commander/commander_params.c", "bitmask: bit 0 Mission, bit 1 Hold/Auto, bit 2 Offboard (value 4)"),
    "EKF2_EV_CTRL": ("src/modules/ekf2/params_external_vision.yaml", "bitmask 0-15: horizontal, vertical position, velocity, yaw"),
    "EKF2_EV_DELAY": ("src/modules/ekf2/params_external_vision.yaml", "FLOAT ms, 0-300"),
    "EKF2_HGT_REF": ("src/modules/ekf2/module.yaml", "enum 0 baro, 1 GPS, 2 range, 3 vision"),
    "MPC_THR_HOVER": ("src/modules/mc_pos_control/multicopter_position_control_params.c", "hover thrust, normalised"),
    "MPC_TILTMAX_AIR": ("src/modules/mc_pos_control/multicopter_position_control_params.c", "maximum tilt in air, deg, default 45"),
    "COM_DL_LOSS_T": ("src/modules/commander/commander_params.c", "data link loss timeout, s (NAV_DLL_ACT then acts)"),
    "MPC_USE_HTE": ("src/modules/mc_pos_control/multicopter_position_control_params.c",
                    "use the hover thrust estimator's estimate for MPC_THR_HOVER"),
    "MAV_x_RATE": ("src/modules/mavlink/module.yaml (MAV_0_RATE, MAV_1_RATE, ...)", "maximum data rate of MAVLink instance x, B/s"),
    "MAV_SIGN_CFG": ("src/modules/mavlink/mavlink_params.c (PX4 v1.13-v1.17; removed in v1.18)",
                     "MAVLink 2 signing configuration (the key itself: SETUP_SIGNING message over USB)"),
}
