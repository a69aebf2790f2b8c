"""Arena alignment in flight (lockstep, :mod:`flightsamp.sim.sitl.lockstep`) against a SIL vehicle whose local frame is placed as
PX4's EKF2 places it (origin 1.5 m above the ground, a height error drawn at boot), and the lab case where EKF2 fuses
the mocap and the local frame is the mocap's."""

import dataclasses

import numpy as np
import pytest
from flightsamp.sim.sitl.lockstep import LockstepWorld, fly_embedded, plan_vehicle
from flightsamp.sim.sitl.plant import VehicleModel
from flightsamp.sim.sitl.vehicle import SitlVehicle
from flightsamp.sim.sitl.vehicle_config import PX4_LOCAL_ORIGIN_NED_M, VehicleConfig

from flightsamp.bridge.flight_config import FlightStatus, FlyConfig
from flightsamp.logs.mcap_reader import iter_messages, read_metadata
from flightsamp.logs.mcap_writer import LogWriter


def _truth_recorder(world):
    rec = []
    world.hooks.append(lambda t: rec.append((t, world.vehicle.plant.x[0:3].copy())))
    return rec


def _vision_sample(v):
    """A VISION_POSITION_ESTIMATE of the vehicle's true pose (NED)."""
    from flightsamp.bridge.link import mavlink

    x, y, z = v.plant.x[0:3]
    return mavlink.MAVLink_vision_position_estimate_message(0, y, x, -z, 0.0, 0.0, 0.0)


def test_sil_vision_fusion_is_one_notion_for_the_frame_and_estimator_status():
    """EKF2 fuses the vision when EKF2_EV_CTRL enables it and samples arrive, and its local frame resets onto the vision
    frame when fusion starts: a sample with EKF2_EV_CTRL 0 moves nothing, the first sample after it is set to 15 resets
    the frame as ESTIMATOR_STATUS starts reporting horizontal aiding; fusion stops with the samples, the frame stays."""
    from flightsamp.sim.sitl.estimator import VISION_TIMEOUT_S

    from flightsamp.bridge.clock import ManualClock

    cfg = VehicleConfig(start_pos_enu=(-2.0, -1.0, 0.0), local_origin_ned_m=(0.1, -0.2, 2.12), seed=7)
    v = SitlVehicle(VehicleModel(), cfg, clock=ManualClock())
    try:
        v.params["EKF2_EV_CTRL"][0], v.params["EKF2_HGT_REF"][0] = 0, 3
        boot_offset = v.local_offset_enu().copy()
        assert np.linalg.norm(boot_offset) > 1.0
        v._vision(_vision_sample(v))
        assert v.vision_fusion() == (False, False) and not v.ekf_fuses_vision()
        np.testing.assert_array_equal(v.local_offset_enu(), boot_offset)          # not fused: no reset
        v.params["EKF2_EV_CTRL"][0] = 15
        v._vision(_vision_sample(v))
        assert v.vision_fusion() == (True, True) and v.ekf_fuses_vision()
        np.testing.assert_array_equal(v.local_offset_enu(), np.zeros(3))          # fusion started: reset onto vision
        v.plant.t += VISION_TIMEOUT_S + 0.1
        assert not v.ekf_fuses_vision()                                           # samples stopped: fusion stops
        np.testing.assert_array_equal(v.local_offset_enu(), np.zeros(3))          # the frame stays where it was reset
    finally:
        v.stop()


def test_sil_local_frame_is_placed_as_ekf2_places_it():
    """At boot the estimate reads the configured origin less the height error (0.05–0.3 m, drawn per boot from the
    seed), horizontally at the vehicle; a reboot draws again; vision moves the fused axes onto the vision frame."""
    from flightsamp.bridge.clock import ManualClock

    cfg = VehicleConfig(start_pos_enu=(-2.0, -1.0, 0.0), local_origin_ned_m=(0.1, -0.2, 2.12), ekf_height_error_m=(0.05, 0.3), seed=7)
    v = SitlVehicle(VehicleModel(), cfg, clock=ManualClock())
    try:
        e = v.height_error_m
        assert 0.05 <= abs(e) <= 0.3
        est_ned = v._message("LOCAL_POSITION_NED")
        np.testing.assert_allclose((est_ned.x, est_ned.y, est_ned.z), (0.1, -0.2, 2.12 - e), atol=1e-6)
        draws = {round(SitlVehicle(VehicleModel(), VehicleConfig(local_origin_ned_m=(0, 0, 1), ekf_height_error_m=(0.05, 0.3),
                                                                  seed=s), clock=ManualClock()).height_error_m, 9) for s in range(6)}
        assert len(draws) == 6 and all(0.05 <= abs(d) <= 0.3 for d in draws)
        v.reboot()
        assert v.height_error_m != e and 0.05 <= abs(v.height_error_m) <= 0.3
        # vision fused: EKF2_EV_CTRL bit 0 → horizontal onto the vision frame; height only with EKF2_HGT_REF 3 and bit 1
        v.params["EKF2_EV_CTRL"][0] = 1
        v._vision(_vision_sample(v))
        off = v.local_offset_enu()
        assert off[0] == off[1] == 0.0 and off[2] == pytest.approx(-2.12 + v.height_error_m)
        v.params["EKF2_EV_CTRL"][0], v.params["EKF2_HGT_REF"][0] = 3, 3
        v._vision(_vision_sample(v))
        np.testing.assert_array_equal(v.local_offset_enu(), np.zeros(3))
    finally:
        v.stop()
    with pytest.raises(ValueError):
        VehicleConfig(local_origin_ned_m=(0.0, float("nan"), 1.0))
    with pytest.raises(ValueError):
        VehicleConfig(ekf_height_error_m=(0.3, 0.05))


@pytest.mark.parametrize("mode", ["position", "attitude"])
def test_vehicle_at_aligns_a_px4_like_local_frame(short_plan, tmp_path, mode):
    """The bridge is told where the vehicle stands (its start, below the plan's); the vehicle's local origin is 1.5 m
    above the ground plus its height error. The alignment's translation is exactly that offset, the true vehicle
    flies the plan in the arena within its tubes (the estimate and the truth agree once mapped), and the log records
    the map and keeps /state in arena coordinates."""
    model, vcfg = plan_vehicle(short_plan, seed=3)
    assert vcfg.local_origin_ned_m == PX4_LOCAL_ORIGIN_NED_M
    path = tmp_path / "f.mcap"
    with LockstepWorld(model, vcfg) as w:
        off = w.vehicle.local_offset_enu()
        assert off[2] == pytest.approx(-1.5 + w.vehicle.height_error_m) and abs(w.vehicle.height_error_m) >= 0.05
        truth = _truth_recorder(w)
        log = LogWriter(path, source="sitl")
        res = w.fly(short_plan, FlyConfig(mode=mode, hold_after_s=0.5), log=log)
        log.close()
        a = w.bridge.align
    assert res.status is FlightStatus.COMPLETED, res.message
    assert a.source == "vehicle-at" and a.yaw_rad == 0.0
    np.testing.assert_allclose(a.translation_m, off, atol=1e-5)   # float32 on the wire
    T = np.array([t for t, _ in truth])
    X = np.array([x for _, x in truth])
    ts = short_plan.desired.time_s
    pt = T - res.plan_start_s
    inside = (pt >= 0) & (pt <= short_plan.duration_s)
    qn = np.stack([np.interp(pt[inside], ts, short_plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(pt[inside], ts, short_plan.r_q[:, i]) for i in range(3)], 1)
    assert inside.sum() > 100 and np.all(np.abs(X[inside] - qn) <= rq + 0.03), np.max(np.abs(X[inside] - qn) - rq)
    # the bridge's arena pose is the truth (measured at its stamp) once mapped
    ft, fp = np.array(res.flown_t) + res.plan_start_s, np.array(res.flown_pos)
    tr = np.stack([np.interp(ft, T, X[:, i]) for i in range(3)], 1)
    assert np.max(np.abs(fp - tr)) < 0.01
    meta = read_metadata(path)["arena_alignment"]
    assert meta["source"] == "vehicle-at" and np.allclose(eval(meta["translation_m"]), off, atol=1e-5)   # noqa: S307 (a JSON list)
    first = next(m for topic, _, m in iter_messages(path, ["/state"]))
    np.testing.assert_allclose(first["pos"][0:2], vcfg.start_pos_enu[0:2], atol=1e-3)
    assert abs(first["pos"][2]) < 1e-3   # on the ground in the arena, not at the local origin's −1.5 m


def test_without_vehicle_at_a_px4_like_vehicle_is_refused_naming_the_flag(short_plan):
    """PX4's local origin is not where the vehicle stands: without --vehicle-at the estimate puts the vehicle 1.5 m
    below the arena's floor, and preflight refuses (nothing armed, nothing streamed) naming --vehicle-at."""
    model, vcfg = plan_vehicle(short_plan)
    with LockstepWorld(model, vcfg) as w:
        res = w.fly(short_plan, FlyConfig(), vehicle_at=None)
        assert not w.vehicle.armed and w.vehicle.sp_count == 0
    assert res.status is FlightStatus.PREFLIGHT_FAILED
    assert "geofence" in res.message and "--vehicle-at X,Y,Z[,YAW]" in res.message, res.message


def test_plan_far_from_the_vehicle_names_vehicle_at(short_plan):
    """A vehicle whose estimate is the truth but which stands 1 m from the plan's start: the refusal names the fix,
    and with --vehicle-at at the wrong place it says the place came from --vehicle-at."""
    model, _ = plan_vehicle(short_plan)
    d0 = short_plan.desired.samples[0]
    vcfg = VehicleConfig(start_pos_enu=(float(d0[0]) + 1.0, float(d0[1]), 0.0))
    with LockstepWorld(model, vcfg) as w:
        res = w.fly(short_plan, FlyConfig(), vehicle_at=None)
    assert res.status is FlightStatus.PREFLIGHT_FAILED
    assert "the plan starts 1.00 m" in res.message and "--vehicle-at X,Y,Z[,YAW]" in res.message, res.message
    model, vcfg = plan_vehicle(short_plan)
    with LockstepWorld(model, vcfg) as w:
        res = w.fly(short_plan, FlyConfig(vehicle_at=(float(d0[0]) + 1.0, float(d0[1]), 0.0)))
    assert res.status is FlightStatus.PREFLIGHT_FAILED and "by --vehicle-at" in res.message, res.message


def test_mocap_fused_local_frame_is_the_arena(short_plan):
    """The lab case: the SIL mocap forwarded as vision and fused (EKF2_EV_CTRL 15, EKF2_HGT_REF vision): the vehicle's
    local frame follows the vision frame, the bridge's map is the identity, and the plan is flown; the same vehicle
    with EKF2 not fusing it (EKF2_EV_CTRL 0) is refused at preflight, its estimate below the arena."""
    model, vcfg = plan_vehicle(short_plan)
    with LockstepWorld(model, vcfg, mocap=True) as w:
        res = w.fly(short_plan, FlyConfig(hold_after_s=0.5))
        assert w.bridge.align.source == "mocap" and w.bridge.align.is_identity
        np.testing.assert_array_equal(w.vehicle.local_offset_enu(), np.zeros(3))
    assert res.status is FlightStatus.COMPLETED, res.message
    ignoring = dataclasses.replace(vcfg, params={**vcfg.params, "EKF2_EV_CTRL": (0, vcfg.params["EKF2_EV_CTRL"][1])})
    with LockstepWorld(model, ignoring, mocap=True, fuse_mocap=False) as w:
        res = w.fly(short_plan, FlyConfig())
    assert res.status is FlightStatus.PREFLIGHT_FAILED and "EKF2_EV_CTRL" in res.message, res.message


def test_fly_embedded_puts_the_vehicle_at_vehicle_at(short_plan):
    """``fly --vehicle-at`` on the embedded SIL vehicle puts it there: a place below the plan's start flies."""
    d0 = short_plan.desired.samples[0]
    at = (float(d0[0]) + 0.2, float(d0[1]) - 0.2, 0.0, 0.0)
    res = fly_embedded(short_plan, FlyConfig(vehicle_at=at, hold_after_s=0.2))
    assert res.status is FlightStatus.COMPLETED, res.message
    assert any("arena aligned (vehicle-at)" in text for _, text in res.events)


@pytest.mark.parametrize("mode", ["position", "attitude"])
def test_a_rotated_local_frame_is_aligned_by_the_yaw(short_plan, mode):
    """The vehicle's local axes rotated 0.7 rad against the arena's (as PX4's NED is against a lab's walls): told the
    yaw (--vehicle-at's fourth number), the bridge flies the plan in the arena, setpoints rotated into the local
    frame and the telemetry (pose, velocity, attitude) back; the true vehicle stays within its tubes."""
    import dataclasses

    model, vcfg = plan_vehicle(short_plan, seed=5)
    vcfg = dataclasses.replace(vcfg, local_yaw_rad=0.7)
    with LockstepWorld(model, vcfg) as w:
        est = w.vehicle._message("LOCAL_POSITION_NED")
        np.testing.assert_allclose((est.x, est.y), (0.0, 0.0), atol=1e-6)   # the local origin at the boot position
        truth = _truth_recorder(w)
        res = w.fly(short_plan, FlyConfig(mode=mode, hold_after_s=0.2))
        assert w.bridge.align.yaw_rad == pytest.approx(0.7)
    assert res.status is FlightStatus.COMPLETED, res.message
    T = np.array([t for t, _ in truth])
    X = np.array([x for _, x in truth])
    pt = T - res.plan_start_s
    inside = (pt >= 0) & (pt <= short_plan.duration_s)
    ts = short_plan.desired.time_s
    qn = np.stack([np.interp(pt[inside], ts, short_plan.q_n[:, i]) for i in range(3)], 1)
    rq = np.stack([np.interp(pt[inside], ts, short_plan.r_q[:, i]) for i in range(3)], 1)
    assert inside.sum() > 100 and np.all(np.abs(X[inside] - qn) <= rq + 0.03), np.max(np.abs(X[inside] - qn) - rq)


def test_a_wrong_yaw_flies_the_plan_rotated_unseen(short_plan):
    """The same rotated vehicle told the wrong yaw (0): the bridge's arena view turns with the vehicle's estimate, so no
    monitor can see it, and the true vehicle flies the plan rotated about its start (why --vehicle-at's YAW must be
    the arena's true rotation against PX4's local axes: north for PX4 with a magnetometer)."""
    import dataclasses

    model, vcfg = plan_vehicle(short_plan, seed=5)
    vcfg = dataclasses.replace(vcfg, local_yaw_rad=0.7)
    d0 = short_plan.desired.samples[0]
    with LockstepWorld(model, vcfg) as w:
        truth = _truth_recorder(w)
        res = w.fly(short_plan, FlyConfig(mode="position", vehicle_at=(float(d0[0]), float(d0[1]), 0.0, 0.0)))
    X = np.array([x for _, x in truth])
    end = short_plan.desired.samples[-1][0:3]
    assert res.status is FlightStatus.COMPLETED and np.linalg.norm(X[-1, 0:2] - end[0:2]) > 0.5
