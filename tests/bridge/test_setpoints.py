import math

import numpy as np
import pytest

from flightsamp.bridge import px4
from flightsamp.bridge.fly import Bridge
from flightsamp.bridge.setpoints import SetpointError, SetpointLimits, attitude_target, hold_target, position_target
from flightsamp.control.lee import LeeGains, lee_outer
from flightsamp.dynamics.params import QuadrotorParams

LIM = SetpointLimits(np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 2.0]))


def test_position_target_fields_and_mask():
    q = np.array([0.5, -0.2, 1.0, 0.1, 0.2, 0.3, 0.0, 0.5, -0.1, 0.0, 0.2])
    t = position_target(q, LIM)
    assert t.type_mask == px4.MASK_ALL
    assert t.pos_ned.tolist() == [-0.2, 0.5, -1.0]
    assert t.vel_ned.tolist() == [0.2, 0.1, -0.3]
    assert t.yaw_ned == pytest.approx(math.pi / 2) and t.yaw_rate_ned == pytest.approx(-0.2)
    assert position_target(q, LIM, use_yaw_rate=False).type_mask == 0x0800


@pytest.mark.parametrize("bad", [
    (0, math.nan), (3, math.inf), (9, math.nan),      # NaN / inf anywhere
    (0, 1.5), (2, -0.2),                               # outside the geofence (+5 cm)
    (3, 6.0), (6, 20.0), (10, 5.0),                    # speed, acceleration, yaw rate
])
def test_position_target_rejects_non_finite_and_out_of_limit(bad):
    q = np.zeros(11)
    q[2] = 1.0
    q[bad[0]] = bad[1]
    with pytest.raises(SetpointError):
        position_target(q, LIM)


def test_attitude_target_validation():
    ok = attitude_target([1.0, 0, 0, 0], 0.5, LIM)
    assert ok.type_mask == px4.ATT_IGNORE_RATES and ok.thrust == 0.5
    for q, thr in (([math.nan, 0, 0, 0], 0.5), ([1.0, 0, 0, 0], 1.2), ([1.0, 0, 0, 0], math.nan), ([0.0, 1.0, 0, 0], 0.5)):
        with pytest.raises(SetpointError):
            attitude_target(q, thr, LIM)


def test_hold_target_clamped_into_the_geofence():
    t = hold_target([5.0, 0.0, 3.0], 0.0, LIM)
    assert t.desired_enu[0:3].tolist() == [1.0, 0.0, 2.0] and t.type_mask == px4.MASK_POS_YAW


class _Sink:
    """A link that records what would be sent."""

    def __init__(self):
        self.sent = []
        self.mav = None

    def send(self, msg):
        self.sent.append(msg)


def test_nan_setpoints_are_never_sent(short_plan):
    link = _Sink()
    b = Bridge(short_plan, link)
    good = short_plan.reference(0.5)
    b._send_setpoint(b._setpoint(good), good)
    for k in (0, 3, 9):
        bad = good.copy()
        bad[k] = math.nan
        b._send_setpoint(b._setpoint(bad), bad)
    assert b.result.setpoints_invalid == 3 and len(link.sent) == 4
    for m in link.sent:
        vals = [m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate]
        assert all(math.isfinite(v) for v in vals)


def test_outer_loop_tilt_limited_far_from_the_plan_and_unchanged_near_it():
    """Far off the reference (a climb-out overshoot: the law asks to fall faster than gravity, F_z < 0, a thrust vector
    pointing down, "tilt 180°") the bridge still sends an upright-ish attitude within the limit; near it the command
    is the plain Lee law (what the tubes were computed for)."""
    from flightsamp.bridge.attitude import attitude_command

    p, g = QuadrotorParams(), LeeGains()
    qd = np.zeros(11)
    qd[2] = 1.0
    x = np.zeros(13)
    x[6] = 1.0
    x[2], x[5] = 3.0, 2.0            # 2 m above, climbing at 2 m/s
    assert lee_outer(x, qd, p, g.vector()).R_d[2][2] < 0             # the plain law flips the vehicle
    cmd = attitude_command(x, qd, p, g, 23.6, math.radians(45.0))
    tgt = attitude_target(cmd.quat_enu, min(max(cmd.thrust, 0.0), 1.0), SetpointLimits())
    assert cmd.tilt_limited and 1 - 2 * (tgt.quat_ned_frd[1] ** 2 + tgt.quat_ned_frd[2] ** 2) > math.cos(math.radians(45.0)) - 1e-9
    x[2], x[5] = 1.02, 0.05          # near the reference
    x[0] = 0.03
    plain = lee_outer(x, qd, p, g.vector())
    limited = lee_outer(x, qd, p, g.vector(), max_tilt_rad=math.radians(45.0))
    assert plain.R_d == limited.R_d and plain.thrust_n == limited.thrust_n and not limited.tilt_limited


def test_masked_position_target_ignores_nan_fields_and_never_sends_a_nan():
    from flightsamp.bridge.setpoints import masked_position_target

    q = np.array([0.5, -0.2, 1.0, math.nan, 0.2, math.nan, 0.1, math.nan, math.nan, math.nan, 0.3])
    t = masked_position_target(q, LIM)
    # ENU vx, vz → NED vy, vz; ENU ay, az → NED ax, az; yaw
    assert t.type_mask == px4.IGNORE_VY | px4.IGNORE_VZ | px4.IGNORE_AX | px4.IGNORE_AZ | px4.IGNORE_YAW
    assert t.pos_ned.tolist() == [-0.2, 0.5, -1.0] and t.vel_ned.tolist() == [0.2, 0.0, 0.0]
    assert t.acc_ned.tolist() == [0.0, 0.1, 0.0] and t.yaw_rate_ned == pytest.approx(-0.3)
    m = t.message(None, 10)
    assert all(math.isfinite(v) for v in (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz, m.yaw, m.yaw_rate))
    finite = np.array([0.5, -0.2, 1.0, 0.1, 0.2, 0.3, 0.0, 0.5, -0.1, 0.0, 0.2])
    assert masked_position_target(finite, LIM).type_mask == px4.MASK_ALL
    for i, v in ((0, math.nan), (2, math.nan), (3, math.inf), (9, -math.inf)):   # no position, or infinite: refused
        bad = finite.copy()
        bad[i] = v
        with pytest.raises(SetpointError):
            masked_position_target(bad, LIM)
    fast = q.copy()
    fast[4] = 6.0                                                   # the limits apply to the fields sent
    with pytest.raises(SetpointError, match="speed"):
        masked_position_target(fast, LIM)
