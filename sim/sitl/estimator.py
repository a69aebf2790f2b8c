"""The SIL vehicle's EKF2-like estimator frame and vision fusion (a mixin of :class:`~flightsamp.sim.sitl.vehicle.SitlVehicle`).

The local frame is placed as EKF2 places it at boot (:attr:`~flightsamp.sim.sitl.vehicle_config.VehicleConfig.local_origin_ned_m`,
a height error drawn per boot); an axis on which EKF2 fuses the vision (EKF2_EV_CTRL, EKF2_HGT_REF, samples within
:data:`VISION_TIMEOUT_S`) resets onto the vision frame and stays there. ESTIMATOR_STATUS's flags follow
:meth:`Ekf2Estimator.vision_fusion`. Vision input (VISION_POSITION_ESTIMATE, ODOMETRY with estimator VISION) is
counted, compared with the true pose and its latency measured through TIMESYNC's offset.
"""

from __future__ import annotations

import numpy as np

from flightsamp.bridge import frames, px4
from flightsamp.bridge.arena import ArenaAlignment

#: EKF2 solution status bits (ESTIMATOR_STATUS.flags, ESTIMATOR_STATUS_FLAGS).
EST_ATTITUDE, EST_VELOCITY_HORIZ, EST_VELOCITY_VERT, EST_POS_HORIZ_REL = 1, 2, 4, 8
EST_POS_VERT_ABS, EST_CONST_POS_MODE, EST_PRED_POS_HORIZ_REL = 32, 128, 256
#: Vision older than this is not fused (s).
VISION_TIMEOUT_S = 0.5


class Ekf2Estimator:
    """The estimator part of the SIL vehicle: its local frame and what it fuses of the vision."""

    def _boot_estimator(self) -> None:
        """Place the local frame as EKF2 does at boot (see the module docstring): ``height_error_m`` drawn, vision
        not yet fused."""
        self._vision_reset = (False, False)   # axes (horizontal, height) reset onto the vision frame since boot
        self.height_error_m = 0.0
        o = self.cfg.local_origin_ned_m
        self._ekf_frame = ArenaAlignment.identity()
        if o is not None:
            lo, hi = self.cfg.ekf_height_error_m
            if hi > 0.0:
                self.height_error_m = float(self._est_rng.uniform(lo, hi) * self._est_rng.choice((-1.0, 1.0)))
            est = (o[1], o[0], -o[2] + self.height_error_m)   # the estimate at the boot pose, local ENU
            self._ekf_frame = ArenaAlignment.from_vehicle_at(self.plant.x[0:3], float(self.cfg.local_yaw_rad), est)
        self._frame = self._ekf_frame

    def local_frame(self) -> ArenaAlignment:
        """The map world ENU → local ENU now (an :class:`~flightsamp.bridge.arena.ArenaAlignment`, world as the arena):
        the EKF2-like frame, with the axes that follow a fused vision frame reset onto it (horizontal fusion takes
        the yaw along: EKF2 fuses the vision yaw with EKF2_EV_CTRL 15)."""
        return self._frame

    def _update_frame(self) -> None:
        f = self._ekf_frame
        horizontal, height = self._vision_reset
        if (horizontal or height) and not f.is_identity:
            yaw, (tx, ty, tz) = f.yaw_rad, f.translation_m
            if horizontal:
                yaw, tx, ty = 0.0, 0.0, 0.0
            if height:
                tz = 0.0
            f = ArenaAlignment(yaw, (tx, ty, tz), f.source)
        self._frame = f

    def local_offset_enu(self) -> np.ndarray:
        """p_local − p_world (ENU, m) at the vehicle's position now."""
        x = self.plant.x[0:3]
        return np.array(self._frame.to_local(x)) - x

    def vision_fusion(self) -> tuple[bool, bool]:
        """The axes EKF2 fuses the vision on now, (horizontal position and yaw, height): an axis is fused when
        EKF2_EV_CTRL enables it (bit 0: horizontal position; bit 1 with EKF2_HGT_REF 3, vision: height) and a vision
        sample arrived within ``VISION_TIMEOUT_S``. The local frame's reset and ESTIMATOR_STATUS both follow it."""
        if self.vision_last_t is None or self.plant.t - self.vision_last_t > VISION_TIMEOUT_S:
            return (False, False)
        ev = int(self.params["EKF2_EV_CTRL"][0])
        return (bool(ev & 1), bool(ev & 2) and int(self.params["EKF2_HGT_REF"][0]) == 3)

    def ekf_fuses_vision(self) -> bool:
        """EKF2 fuses the vision's horizontal position (:meth:`vision_fusion`): what ESTIMATOR_STATUS reports."""
        return self.vision_fusion()[0]

    def _vision(self, m) -> None:
        t = self.plant.t
        if m.get_type() == "ODOMETRY":
            if m.estimator_type != px4.MAV_ESTIMATOR_TYPE_VISION and m.estimator_type != 3:
                return
            pos = np.array([m.x, m.y, m.z])
        else:
            pos = np.array([m.x, m.y, m.z])
        if not np.all(np.isfinite(pos)):
            return
        self.vision_count += 1
        self.vision_last_t = t
        fused = self.vision_fusion()
        reset = (self._vision_reset[0] or fused[0], self._vision_reset[1] or fused[1])
        if reset != self._vision_reset:   # fusion starts on an axis: EKF2 resets that axis onto the vision frame
            self._vision_reset = reset
            self._update_frame()
        self.vision_errors_m.append(float(np.linalg.norm(frames.ned_to_enu(pos) - self.plant.x[0:3])))
        off = self.timesync.offset_ns
        if off is not None:
            t_capture_vehicle = (m.time_usec * 1000 + off) * 1e-9   # companion time → vehicle time since boot (PX4's mapping)
            self.vision_latency_s.append(t - self.t_boot - t_capture_vehicle)
