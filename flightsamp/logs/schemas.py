"""The flightsamp MCAP log layout, version 1 (the public contract is ``docs/logs.md``).

One table declares every topic: its schema (a Foxglove well-known protobuf message, or a JSON schema
named ``flightsamp.*``), its frame and what it carries. Writers and readers take topics from here, never
from string literals scattered in the code.

Frames: world ENU (x, y, z up; for the thesis's arena: the OptiTrack frame, which is Z-up but not
georeferenced), body FLU; quaternions in JSON are scalar-first ``[qw, qx, qy, qz]`` body → world (as
:data:`flightsamp.layout.QUADROTOR_STATE`); Foxglove messages use their own ``{x, y, z, w}`` fields.
Times: MCAP ``log_time`` in ns (Unix epoch for real flights and live logs; simulation time for SIL runs,
see the ``clock`` metadata key).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

#: Version of this layout; bumped on any incompatible change (added optional fields are compatible).
LAYOUT_VERSION = 1
#: Name of the file-level metadata record.
METADATA_NAME = "flightsamp"


def _vec(n: int, unit: str, frame: str) -> dict:
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n, "maxItems": n, "description": f"{unit}, {frame}"}


def _obj(title: str, props: dict, required=None) -> dict:
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title, "type": "object",
            "properties": props, "required": list(props) if required is None else list(required)}


_DESIRED_PROPS = {
    "pos": _vec(3, "m", "world ENU"),
    "vel": _vec(3, "m/s", "world ENU"),
    "acc": _vec(3, "m/s^2", "world ENU"),
    "yaw": {"type": "number", "description": "rad, about world z up from x"},
    "yaw_rate": {"type": "number", "description": "rad/s"},
}

#: JSON schemas by name (``schema.name`` in the MCAP file).
JSON_SCHEMAS: dict[str, dict] = {
    "flightsamp.Plan": _obj(
        "flightsamp.Plan",
        {
            "dt_s": {"type": "number"},
            "t0_s": {"type": "number", "description": "s, relative to the log's time origin (metadata t0_ns)"},
            "layout": {"type": "string", "description": "desired layout name (quadrotor_desired)"},
            "desired": {"type": "array", "description": "(N, 11) rows [x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate]"},
            "q_n": {"type": ["array", "null"], "description": "(N, 13) nominal states, QUADROTOR_STATE"},
            "r_q": {"type": ["array", "null"], "description": "(N, 13) state tube radii"},
            "u_n": {"type": ["array", "null"], "description": "(N, 4) nominal inputs"},
            "r_u": {"type": ["array", "null"], "description": "(N, 4) input tube radii"},
            "u_min": {"type": ["array", "null"]},
            "u_max": {"type": ["array", "null"]},
            "gains": {"type": ["object", "null"], "description": "Lee gains k_x, k_v, k_R, k_omega"},
            "uncertainty": {"type": ["object", "null"], "description": "names, nominal, delta (SI)"},
            "mission_path": {"type": ["string", "null"]},
        },
        required=["dt_s", "t0_s", "layout", "desired"],
    ),
    "flightsamp.DesiredState": _obj("flightsamp.DesiredState", _DESIRED_PROPS),
    "flightsamp.Setpoint": _obj("flightsamp.Setpoint", {**_DESIRED_PROPS, "type_mask": {"type": "integer"}},
                                required=list(_DESIRED_PROPS)),
    "flightsamp.VehicleState": _obj(
        "flightsamp.VehicleState",
        {
            "pos": _vec(3, "m", "world ENU"),
            "vel": _vec(3, "m/s", "world ENU"),
            "quat": _vec(4, "-", "scalar-first, body FLU -> world ENU"),
            "omega": _vec(3, "rad/s", "body FLU"),
        },
    ),
    "flightsamp.ControllerState": _obj(
        "flightsamp.ControllerState",
        {
            "e_pos": _vec(3, "m", "world ENU, estimate - reference"),
            "e_vel": _vec(3, "m/s", "world ENU"),
            "e_rot": _vec(3, "rad", "SO(3) error vee(R_d^T R - R^T R_d)/2"),
            "e_omega": _vec(3, "rad/s", "body FLU"),
            "force_body": _vec(3, "N", "body FLU, commanded"),
            "torque_body": _vec(3, "N m", "body FLU, commanded"),
            "pos_d": _vec(3, "m", "world ENU, reference as received"),
            "vel_d": _vec(3, "m/s", "world ENU"),
            "acc_d": _vec(3, "m/s^2", "world ENU"),
            "rpy_d": _vec(3, "rad", "ZYX Euler angles of the controller's desired rotation R_d"),
        },
        required=["e_pos", "e_vel", "e_rot", "e_omega", "force_body", "torque_body"],
    ),
    "flightsamp.Motors": _obj(
        "flightsamp.Motors",
        {
            "u": _vec(4, "model input units (squared rotor speed, thrust = k_f u)", "rotors 1..4"),
            "cmd_hz": _vec(4, "Hz (rev/s)", "rotors 1..4, commanded"),
            "meas_hz": _vec(4, "Hz (rev/s)", "rotors 1..4, measured (null: no new value)"),
            "battery_v": {"type": ["number", "null"]},
        },
        required=["u"],
    ),
    "flightsamp.Imu": _obj("flightsamp.Imu", {"gyro": _vec(3, "rad/s", "body FLU"), "accel": _vec(3, "m/s^2", "body FLU, specific force")}),
    "flightsamp.VisionSent": _obj(
        "flightsamp.VisionSent",
        {"pos": _vec(3, "m", "world ENU"), "quat": _vec(4, "-", "scalar-first, body->world"), "message": {"type": "string"}},
        required=["pos", "quat"],
    ),
    "flightsamp.MonteCarloSummary": {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": "flightsamp.MonteCarloSummary",
                                     "type": "object", "description": "flightsamp.sim.report.ValidationReport.to_dict()"},
}

#: Foxglove well-known protobuf schemas used (module of foxglove_schemas_protobuf, message name).
PROTO_SCHEMAS = {
    "foxglove.PoseInFrame": ("PoseInFrame_pb2", "PoseInFrame"),
    "foxglove.FrameTransform": ("FrameTransform_pb2", "FrameTransform"),
    "foxglove.SceneUpdate": ("SceneUpdate_pb2", "SceneUpdate"),
    "foxglove.Log": ("Log_pb2", "Log"),
}


@dataclass(frozen=True)
class Topic:
    """One channel of the layout: ``name`` (MCAP topic), ``schema`` (a key of JSON_SCHEMAS or PROTO_SCHEMAS), ``doc``."""

    name: str
    schema: str
    doc: str

    @property
    def encoding(self) -> str:
        return "protobuf" if self.schema in PROTO_SCHEMAS else "json"


#: Every topic of layout version 1.
TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic("/plan", "flightsamp.Plan", "the plan, once: desired trajectory, tubes, gains, uncertainty"),
        Topic("/desired", "flightsamp.DesiredState", "the desired trajectory the controller tracked, per sample"),
        Topic("/setpoint", "flightsamp.Setpoint", "setpoints sent to the vehicle (bridge)"),
        Topic("/state", "flightsamp.VehicleState", "vehicle state estimate (telemetry, converted to ENU/FLU)"),
        Topic("/state/pose", "foxglove.PoseInFrame", "the state estimate's pose, frame 'world'"),
        Topic("/mocap/pose", "foxglove.PoseInFrame", "raw motion-capture pose of the vehicle, frame 'world'"),
        Topic("/tf", "foxglove.FrameTransform", "world -> base_link from the state estimate"),
        Topic("/controller", "flightsamp.ControllerState", "controller errors and commanded wrench"),
        Topic("/motors", "flightsamp.Motors", "rotor inputs: model input u, commanded and measured speeds"),
        Topic("/imu", "flightsamp.Imu", "IMU gyro and specific force, body FLU"),
        Topic("/vision", "flightsamp.VisionSent", "vision/mocap messages sent to the autopilot (bridge)"),
        Topic("/events", "foxglove.Log", "bridge events and faults"),
        Topic("/scene", "foxglove.SceneUpdate", "obstacles, rings and tubes (world frame)"),
        Topic("/montecarlo/summary", "flightsamp.MonteCarloSummary", "Monte Carlo validation summary"),
    )
}

def json_schema_bytes(name: str) -> bytes:
    return json.dumps(JSON_SCHEMAS[name], separators=(",", ":")).encode()


def proto_class(name: str):
    """The protobuf message class of a Foxglove schema name (imports foxglove_schemas_protobuf)."""
    import importlib

    module, cls = PROTO_SCHEMAS[name]
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{module}"), cls)
