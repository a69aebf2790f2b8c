"""MAVSDK (the native ``mavsdk`` 4.x library, the outside client) flies the SIL vehicle as it would fly PX4: it finds
the autopilot, reads PX4 flight modes, parameters and telemetry, arms, starts offboard, moves with position setpoints
and lands. Real time over UDP on loopback (MAVSDK runs its own threads and clock): every wait is bounded, its bound
the nominal duration stretched by the scheduling jitter measured at the start of the test (:mod:`jitter`) and three
times that for margin; the commands MAVSDK itself retries (COMMAND_LONG, parameters) are asked again when they time out.

``offboard.start()`` is asked again only after a fresh ``set_position_ned`` (:func:`start_offboard`): MAVSDK 4.1's
offboard plugin stops streaming, and its next ``start()`` answers NO_SETPOINT_SET, once a HEARTBEAT without OFFBOARD
arrives more than 3 s after the last ``start()`` (``OffboardImpl::process_heartbeat``), which a refused or unanswered
start (TIMEOUT after 2 s) followed by a wait reaches."""

import math
import socket
import time

import pytest
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import VehicleConfig
from jitter import measure
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionNedYaw
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

pytestmark = pytest.mark.realtime


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Patience:
    """Wall-clock bounds for waits on a real-time vehicle: nominal × 3 × the measured stretch of a periodic task."""

    def __init__(self):
        self.jitter = measure(0.004, 100)
        self.factor = 3.0 * self.jitter.stretch

    def s(self, nominal_s: float) -> float:
        return nominal_s * self.factor

    def wait(self, predicate, nominal_s: float, step_s: float = 0.02) -> bool:
        deadline = time.monotonic() + self.s(nominal_s)
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(step_s)
        return predicate()

    def retry(self, call, errors, attempts: int = 3):
        """``call()``, asked again (up to ``attempts``) when MAVSDK reports an error such as a timeout."""
        for k in range(attempts):
            try:
                return call()
            except errors:
                if k == attempts - 1:
                    raise
                time.sleep(self.s(0.1))


def start_offboard(off: Offboard, setpoint: PositionNedYaw, patience: Patience, attempts: int = 3) -> None:
    """MAVSDK's offboard sequence, asked again when refused or unanswered: ``set_position_ned(setpoint)`` (sent at once,
    then re-sent at 20 Hz), then ``start()`` (MAV_CMD_DO_SET_MODE OFFBOARD). The setpoint is set before every attempt,
    because MAVSDK drops it (``start()`` then answers NO_SETPOINT_SET) on a non-OFFBOARD HEARTBEAT more than 3 s after
    an earlier ``start()``. Raises the last attempt's OffboardError."""

    def attempt():
        off.set_position_ned(setpoint)
        off.start()

    patience.retry(attempt, OffboardError, attempts)


@pytest.fixture
def patience():
    p = Patience()
    print(f"\nscheduling jitter: {p.jitter}; waits x{p.factor:.1f}")
    return p


@pytest.fixture
def mavsdk_and_vehicle(patience):
    port = _free_udp_port()   # MAVSDK listens (udpin), the vehicle sends there first, as PX4 SITL sends to 14540
    vehicle = SitlVehicle(config=VehicleConfig(remotes=(("127.0.0.1", port),), start_pos_enu=(0.5, -0.2, 0.0))).start()
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(m.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0   # ConnectionResult.SUCCESS
        system = m.first_autopilot(patience.s(5.0))
        assert system is not None, "MAVSDK found no autopilot (HEARTBEAT from component 1, autopilot 12)"
        yield m, system, vehicle
    finally:
        m.destroy()
        vehicle.stop()


def test_mavsdk_flies_the_sil_vehicle_like_px4(mavsdk_and_vehicle, patience):
    _, system, v = mavsdk_and_vehicle
    tel, act, off, par = Telemetry(system), Action(system), Offboard(system), Param(system)
    wait, retry = patience.wait, patience.retry
    assert wait(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0)        # PX4 custom mode decoded (boot mode Hold)
    assert wait(lambda: tel.landed_state() == LandedState.ON_GROUND, 1.0) and not tel.armed()   # EXTENDED_SYS_STATE, 5 Hz
    assert retry(lambda: par.get_param_float("COM_OF_LOSS_T"), ParamError) == pytest.approx(1.0)
    retry(lambda: par.set_param_float("COM_OF_LOSS_T", 0.5), ParamError)
    assert v.params["COM_OF_LOSS_T"][0] == pytest.approx(0.5)
    assert retry(lambda: par.get_param_int("COM_RC_IN_MODE"), ParamError) == 4   # INT32 bytewise, as MAVSDK reads PX4
    retry(lambda: par.set_param_int("COM_OBL_RC_ACT", 4), ParamError)
    assert v.params["COM_OBL_RC_ACT"][0] == 4
    # telemetry in NED: the vehicle starts at ENU (0.5, -0.2, 0) = NED (-0.2, 0.5, 0)
    assert wait(lambda: abs(tel.position_velocity_ned().position.east_m - 0.5) < 1e-6, 2.0)
    assert tel.position_velocity_ned().position.north_m == pytest.approx(-0.2, abs=1e-6)
    # offboard: setpoints first (MAVSDK re-sends the last one at ~20 Hz) for a second, as PX4's docs advise clients,
    # then switch (asked again, the setpoint set again first, if refused or unanswered), then arm in OFFBOARD
    takeoff = PositionNedYaw(-0.2, 0.5, -1.0, 90.0)
    off.set_position_ned(takeoff)
    assert wait(lambda: v.sp_first_t is not None and v.sp_last_t - v.sp_first_t >= 1.0, 1.5), (v.sp_count, v.sp_first_t)
    start_offboard(off, takeoff, patience)
    retry(act.arm, ActionError)
    assert wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD and tel.armed(), 2.0)
    assert wait(lambda: tel.position_velocity_ned().position.down_m < -0.95, 6.0), tel.position_velocity_ned()
    assert wait(lambda: tel.landed_state() == LandedState.IN_AIR, 1.0)
    off.set_position_ned(PositionNedYaw(0.3, 0.5, -1.0, 90.0))               # 0.5 m north
    assert wait(lambda: abs(tel.position_velocity_ned().position.north_m - 0.3) < 0.03, 6.0), tel.position_velocity_ned()
    # attitude in NED/FRD: heading 90° (east) is ENU yaw 0, the vehicle's start heading
    q = tel.attitude_quaternion()
    yaw_ned = math.degrees(math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2)))
    assert yaw_ned == pytest.approx(90.0, abs=2.0)
    assert abs(v.plant.x[1] - 0.3) < 0.05 and abs(v.plant.x[2] - 1.0) < 0.05   # the true state agrees (ENU y = north)
    retry(act.land, ActionError)
    assert wait(lambda: not tel.armed(), 6.0), v.events
    assert v.plant.on_ground and any(e == "disarmed (landed)" for _, e in v.events)
    assert v.sp_rejected == 0 and v.sp_count > 20


def test_mavsdk_documented_offboard_flow_is_accepted_as_px4_accepts_it(mavsdk_and_vehicle, patience):
    """MAVSDK 4.1's documented offboard flow: arm (in the boot mode, Hold), one ``set_position_ned``, then
    ``offboard.start()``, which asks for OFFBOARD at once. PX4 v1.15.4 SITL accepted it (its offboard check wants a
    setpoint within COM_OF_LOSS_T, not a stream of some duration) and held the target; so must the SIL vehicle, which
    before answered COMMAND_DENIED. ``start()`` is called once and must succeed the first time."""
    _, system, v = mavsdk_and_vehicle
    tel, act, off = Telemetry(system), Action(system), Offboard(system)
    wait, retry = patience.wait, patience.retry
    assert wait(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0)
    retry(act.arm, ActionError)
    assert wait(lambda: tel.armed(), 2.0)
    off.set_position_ned(PositionNedYaw(-0.2, 0.5, -1.5, 90.0))
    off.start()                                                             # no retry: PX4 accepts it at once
    assert wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 2.0), v.events
    assert any(e == "mode AUTO.LOITER -> OFFBOARD (commanded)" for _, e in v.events), v.events
    assert not any(e.startswith("OFFBOARD denied") for _, e in v.events), v.events
    assert wait(lambda: abs(v.plant.x[2] - 1.5) < 0.11, 8.0), v.plant.x[:3]   # holds the target, as PX4 within 0.11 m
    assert abs(v.plant.x[0] - 0.5) < 0.11 and abs(v.plant.x[1] + 0.2) < 0.11
    off.stop()
    retry(act.land, ActionError)
    assert wait(lambda: not tel.armed(), 8.0), v.events


def test_mavsdk_offboard_start_after_a_refusal_needs_the_setpoint_set_again(mavsdk_and_vehicle, patience):
    """A refused ``offboard.start()`` (PX4 refuses OFFBOARD with position setpoints until EKF2's local position is
    valid) leaves MAVSDK streaming only until a non-OFFBOARD HEARTBEAT comes more than 3 s after that start; then the
    stream stops and a bare ``start()`` answers NO_SETPOINT_SET, the error a bare retry met under load.
    :func:`start_offboard` sets the setpoint again first, and the vehicle enters OFFBOARD once its position is valid."""
    _, system, v = mavsdk_and_vehicle
    tel, off = Telemetry(system), Offboard(system)
    wait = patience.wait
    assert wait(lambda: tel.flight_mode() == FlightMode.HOLD, 3.0)
    v.local_position_valid_t = math.inf                                     # EKF2 local position not valid (yet)
    hover = PositionNedYaw(-0.2, 0.5, -1.0, 90.0)
    off.set_position_ned(hover)
    with pytest.raises(OffboardError, match="COMMAND_DENIED"):
        off.start()
    assert any(e == "OFFBOARD denied: position setpoints and no valid local position" for _, e in v.events), v.events
    assert off.is_active()                                                  # still streaming right after the refusal
    assert wait(lambda: not off.is_active(), 3.0 + 1.0 + 0.5), v.sp_count   # 3 s, then the next 1 Hz HEARTBEAT
    n = v.sp_count
    with pytest.raises(OffboardError, match="NO_SETPOINT_SET"):
        off.start()
    assert tel.flight_mode() == FlightMode.HOLD and v.sp_count == n          # nothing was sent, the mode is unchanged
    v.local_position_valid_t = v.plant.t                                    # the local position becomes valid
    start_offboard(off, hover, patience)
    assert wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 2.0), v.events
    assert any(e == "mode AUTO.LOITER -> OFFBOARD (commanded)" for _, e in v.events), v.events
    assert off.is_active() and v.sp_count > n
