"""Foxglove protobuf messages for one arm, built from an ``MjModel``/``MjData`` and a step sample.

Pure message building: no file I/O and no physics. Every well-known topic uses
Foxglove's own schema (``foxglove-schemas-protobuf``). Foxglove has no schema for
DC-motor telemetry or controller diagnostics, so ``/motors`` and ``/controller`` use
two small schemas of this package, ``arm4dof.MotorStates`` and ``arm4dof.ControllerState``:
flat, named, SI-suffixed numeric fields that Foxglove's Plot panel plots directly
(e.g. ``/motors.motors[0].current_a``). See :data:`CUSTOM_SCHEMAS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from numpy.typing import NDArray

__all__ = ["StepSample", "CUSTOM_SCHEMAS", "MotorStates", "ControllerState", "body_names",
           "joint_states", "motor_states", "controller_state", "tip_pose", "frame_transforms",
           "scene_update", "compressed_image"]

WORLD = "world"


@dataclass(frozen=True)
class StepSample:
    """What one logged instant holds; arrays are 1-D, per joint or per motor (SI units).

    Attributes:
        time_s: Simulation time of the sample [s]; also the MCAP log time.
        q_rad, qd_rad_s: Joint angles [rad] and velocities [rad/s], per dof.
        torque_nm: Joint torque the motors apply [N m], per motor (``/joint_states`` effort).
        voltage_v, current_a: Motor terminal voltage [V] and winding current [A].
        tip_m, ref_m: Measured and reference tip position [m].
        tip_quat: Tip orientation (w, x, y, z) in the world frame.
        criterion, damping, saturated: Controller diagnostics; ``None`` without a controller.
    """

    time_s: float
    q_rad: NDArray
    qd_rad_s: NDArray
    torque_nm: NDArray
    voltage_v: NDArray
    current_a: NDArray
    tip_m: NDArray
    ref_m: NDArray
    tip_quat: NDArray
    criterion: float | None = None
    damping: float | None = None
    saturated: NDArray | None = None


def _custom_file() -> descriptor_pb2.FileDescriptorProto:
    """The ``arm4dof/telemetry.proto`` file, written as a descriptor (no protoc needed)."""
    f = descriptor_pb2.FileDescriptorProto(name="arm4dof/telemetry.proto", package="arm4dof", syntax="proto3",
                                           dependency=["google/protobuf/timestamp.proto"])
    T = descriptor_pb2.FieldDescriptorProto
    opt, rep = T.LABEL_OPTIONAL, T.LABEL_REPEATED

    def message(name: str, fields: list[tuple[str, int, int, str]]) -> None:
        msg = f.message_type.add(name=name)
        for number, (fname, ftype, label, type_name) in enumerate(fields, start=1):
            field = msg.field.add(name=fname, number=number, type=ftype, label=label)
            if type_name:
                field.type_name = type_name

    stamp = ("timestamp", T.TYPE_MESSAGE, opt, ".google.protobuf.Timestamp")
    message("MotorState", [("name", T.TYPE_STRING, opt, ""), ("voltage_v", T.TYPE_DOUBLE, opt, ""),
                           ("current_a", T.TYPE_DOUBLE, opt, ""), ("torque_nm", T.TYPE_DOUBLE, opt, ""),
                           ("electrical_power_w", T.TYPE_DOUBLE, opt, "")])
    message("MotorStates", [stamp, ("motors", T.TYPE_MESSAGE, rep, ".arm4dof.MotorState")])
    message("ControllerState", [stamp, ("controller", T.TYPE_STRING, opt, ""),
                                ("criterion", T.TYPE_DOUBLE, opt, ""), ("damping", T.TYPE_DOUBLE, opt, ""),
                                ("singular", T.TYPE_BOOL, opt, ""), ("saturated", T.TYPE_BOOL, rep, ""),
                                ("any_saturated", T.TYPE_BOOL, opt, ""), ("tip_error_m", T.TYPE_DOUBLE, opt, "")])
    return f


def _custom_classes() -> tuple[type, type]:
    pool = descriptor_pool.Default()
    try:
        pool.FindFileByName("arm4dof/telemetry.proto")
    except KeyError:
        assert timestamp_pb2.Timestamp  # its file must be in the pool first
        pool.Add(_custom_file())
    return tuple(message_factory.GetMessageClass(pool.FindMessageTypeByName(f"arm4dof.{n}"))
                 for n in ("MotorStates", "ControllerState"))


#: ``arm4dof.MotorStates`` (per motor: name, voltage_v, current_a, torque_nm, electrical_power_w).
#: ``arm4dof.ControllerState`` (criterion, damping, singular, saturated[], any_saturated, tip_error_m).
MotorStates, ControllerState = _custom_classes()
#: The only schemas not named ``foxglove.*``: Foxglove has none for these quantities.
CUSTOM_SCHEMAS = ("arm4dof.MotorStates", "arm4dof.ControllerState")


def body_names(model: mujoco.MjModel) -> list[str]:
    """Frame name of every body: its MJCF name, or ``body<i>`` when unnamed; body 0 is ``world``."""
    return [WORLD if i == 0 else (model.body(i).name or f"body{i}") for i in range(model.nbody)]


def _ns(time_s: float) -> int:
    return int(round(time_s * 1e9))


def _stamp(timestamp, time_s: float) -> None:
    """Set a ``google.protobuf.Timestamp`` to ``time_s`` [s], rounded to the nanosecond (as its
    ``FromNanoseconds``, without the call)."""
    timestamp.seconds, timestamp.nanos = divmod(_ns(time_s), 1_000_000_000)


# Each builder below makes its message, or, given ``msg`` (one it made before for the same names),
# sets that message's fields in place: a recorder serialises each message before the next sample, so
# it refills one message per topic instead of building new protobuf objects at every sample. Both
# give the same bytes.

def joint_states(names: list[str], s: StepSample, effort_nm: NDArray, msg: JointStates | None = None
                 ) -> JointStates:
    """``foxglove.JointStates``: position [rad], velocity [rad/s] and effort [N m] per joint."""
    if msg is None:
        msg = JointStates()
        for name in names:
            msg.joints.add(name=name)
    _stamp(msg.timestamp, s.time_s)
    for joint, q, qd, tau in zip(msg.joints, s.q_rad.tolist(), s.qd_rad_s.tolist(), effort_nm.tolist()):
        joint.position, joint.velocity, joint.effort = q, qd, tau
    return msg


def motor_states(names: list[str], s: StepSample, msg=None):
    """``arm4dof.MotorStates``: voltage [V], current [A], joint torque [N m], power u i [W]."""
    if msg is None:
        msg = MotorStates()
        for name in names:
            msg.motors.add(name=name)
    _stamp(msg.timestamp, s.time_s)
    for motor, u, i, tau in zip(msg.motors, s.voltage_v.tolist(), s.current_a.tolist(), s.torque_nm.tolist()):
        motor.voltage_v, motor.current_a, motor.torque_nm, motor.electrical_power_w = u, i, tau, u * i
    return msg


def controller_state(controller: str, s: StepSample, msg=None):
    """``arm4dof.ControllerState``: the criterion, the damping, the saturation flags, |x_ref - x| [m]."""
    sat = [] if s.saturated is None else np.asarray(s.saturated, bool).tolist()
    if msg is None:
        msg = ControllerState(controller=controller)
    msg.criterion, msg.damping, msg.singular = float(s.criterion), float(s.damping), bool(s.damping > 0)
    msg.any_saturated, msg.tip_error_m = any(sat), float(np.linalg.norm(s.ref_m - s.tip_m))
    _stamp(msg.timestamp, s.time_s)
    del msg.saturated[:]
    msg.saturated.extend(sat)
    return msg


def tip_pose(time_s: float, position_m: NDArray, quat_wxyz: NDArray | None = None,
             msg: PoseInFrame | None = None) -> PoseInFrame:
    """``foxglove.PoseInFrame`` in ``world``; identity orientation when ``quat_wxyz`` is None."""
    if msg is None:
        msg = PoseInFrame(frame_id=WORLD)
    _stamp(msg.timestamp, time_s)
    p = msg.pose.position
    p.x, p.y, p.z = np.asarray(position_m, dtype=float).tolist()
    w, x, y, z = (1.0, 0.0, 0.0, 0.0) if quat_wxyz is None else np.asarray(quat_wxyz, dtype=float).tolist()
    o = msg.pose.orientation
    o.w, o.x, o.y, o.z = w, x, y, z
    return msg


def frame_transforms(model: mujoco.MjModel, data: mujoco.MjData, names: list[str], time_s: float,
                     msg: FrameTransforms | None = None) -> FrameTransforms:
    """``foxglove.FrameTransforms``: every body's pose relative to its parent body (from xpos/xquat)."""
    parents = model.body_parentid.tolist()
    if msg is None:
        msg = FrameTransforms()
        for b in range(1, model.nbody):
            msg.transforms.add(parent_frame_id=names[parents[b]], child_frame_id=names[b])
    inv, rel_q, rel_p = np.zeros(4), np.zeros(4), np.zeros(3)
    seconds, nanos = divmod(_ns(time_s), 1_000_000_000)
    for b, tf in enumerate(msg.transforms, start=1):
        parent = parents[b]
        mujoco.mju_negQuat(inv, data.xquat[parent])
        mujoco.mju_mulQuat(rel_q, inv, data.xquat[b])
        mujoco.mju_rotVecQuat(rel_p, data.xpos[b] - data.xpos[parent], inv)
        tf.timestamp.seconds, tf.timestamp.nanos = seconds, nanos
        tf.translation.x, tf.translation.y, tf.translation.z = rel_p.tolist()
        tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = rel_q.tolist()
    return msg


def _set_pose(pose, pos: NDArray, quat: NDArray) -> None:
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in pos)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = (float(v) for v in quat)


def _add_geom(entity, model: mujoco.MjModel, g: int) -> None:
    """Add geom ``g`` to ``entity`` as Foxglove primitives in its body's frame (planes are skipped)."""
    kind, size, rgba = int(model.geom_type[g]), model.geom_size[g], model.geom_rgba[g]
    pos, quat = model.geom_pos[g], model.geom_quat[g]
    G = mujoco.mjtGeom
    prims = []
    if kind == G.mjGEOM_SPHERE:
        prims.append((entity.spheres.add(), pos, np.full(3, 2 * size[0])))
    elif kind in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
        prims.append((entity.cylinders.add(), pos, np.array([2 * size[0], 2 * size[0], 2 * size[1]])))
        if kind == G.mjGEOM_CAPSULE:
            axis = np.zeros(3)
            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, size[1]]), quat)
            for sign in (-1, 1):
                prims.append((entity.spheres.add(), pos + sign * axis, np.full(3, 2 * size[0])))
    elif kind in (G.mjGEOM_BOX, G.mjGEOM_ELLIPSOID):
        prims.append((entity.cubes.add(), pos, 2 * size))
    for prim, p, extent in prims:
        _set_pose(prim.pose, p, quat)
        prim.size.x, prim.size.y, prim.size.z = (float(v) for v in extent)
        prim.color.r, prim.color.g, prim.color.b, prim.color.a = (float(v) for v in rgba)


def scene_update(model: mujoco.MjModel, names: list[str], time_s: float) -> SceneUpdate:
    """``foxglove.SceneUpdate``: one entity per body, frame-locked to its ``/tf`` frame."""
    msg, ns = SceneUpdate(), _ns(time_s)
    for b in range(model.nbody):
        geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == b]
        if not geoms:
            continue
        entity = msg.entities.add(frame_id=names[b], id=f"body/{names[b]}", frame_locked=True)
        entity.timestamp.FromNanoseconds(ns)
        for g in geoms:
            _add_geom(entity, model, g)
    return msg


def compressed_image(time_s: float, frame_id: str, jpeg: bytes) -> CompressedImage:
    """``foxglove.CompressedImage`` holding one JPEG."""
    msg = CompressedImage(frame_id=frame_id, data=jpeg, format="jpeg")
    msg.timestamp.FromNanoseconds(_ns(time_s))
    return msg
