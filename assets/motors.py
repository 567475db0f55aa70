"""``--attach-motors DATASHEET.toml``: replace a model's actuators by ``<dcmotor>`` actuators through ``mujoco.MjSpec``.

The criteria drive DC motors by voltage (eqs 9-11), so a model with ``<motor>``, ``<position>``
or any other actuator cannot run as it is. A datasheet gives the motor and gearbox of every joint,
one ``[default]`` table and optional ``[joint.<name>]`` tables that override it key by key::

    [default]
    resistance_ohm = 1.16                   # R, terminal resistance [Ohm]               (required)
    torque_constant_nm_per_a = 0.0603       # Kt [N m/A]                                 (required)
    back_emf_v_s_per_rad = 0.0604           # Ke [V s/rad]; default Kt (MuJoCo uses sqrt(Kt Ke))
    inductance_h = 0.00033                  # L [H]; 0 (default): no winding dynamics
    gear = 156                              # N, gear ratio (joint speed = motor speed / N) (required)
    current_limit_a = 5.0                   # i_max of the drive [A]                     (required)
    voltage_v = 48.0                        # the drive's supply: ctrlrange = +-voltage_v [V] (required)
    rotor_inertia_kg_m2 = 1.42e-5           # I, rotor side (reaches the joint as N^2 I); default 0
    rotor_friction_nm_s_per_rad = 5.24e-6   # B, rotor-side viscous friction (N^2 B at the joint); default 0

    [joint.elbow]                           # a joint's own values, over [default]
    gear = 100

Every hinge and slide joint of the model gets one dcmotor named ``dc_<joint>`` with a joint
transmission; every actuator the model had is removed. The datasheet of ``assets/arm4dof.xml``
(``maxon RE 40 148877 + GP 42 C 156:1 + ESCON 50/5``), attached to that model, reproduces its
actuators exactly. How to size the values: the README's "Any model" section.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco

from arm4dof.errors import ConfigFileError

from .toml_file import check_keys, number, read_toml

__all__ = ["MotorSpec", "Datasheet", "load_datasheet", "parse_datasheet", "attach_motors"]

#: Keys of a motor table: required ones first.
REQUIRED = ("resistance_ohm", "torque_constant_nm_per_a", "gear", "current_limit_a", "voltage_v")
OPTIONAL = ("back_emf_v_s_per_rad", "inductance_h", "rotor_inertia_kg_m2", "rotor_friction_nm_s_per_rad")
_STRICT = {"resistance_ohm", "torque_constant_nm_per_a", "gear", "current_limit_a", "voltage_v",
           "back_emf_v_s_per_rad"}  # > 0; the others >= 0


@dataclass(frozen=True)
class MotorSpec:
    """One joint's motor, gearbox and drive, SI units (module docstring)."""

    resistance_ohm: float
    torque_constant_nm_per_a: float
    gear: float
    current_limit_a: float
    voltage_v: float
    back_emf_v_s_per_rad: float
    inductance_h: float = 0.0
    rotor_inertia_kg_m2: float = 0.0
    rotor_friction_nm_s_per_rad: float = 0.0


@dataclass(frozen=True)
class Datasheet:
    """A validated datasheet: the default motor and the joints' own (merged over it)."""

    source: str
    default: dict[str, float]
    joints: dict[str, dict[str, float]]

    def motor(self, joint: str) -> MotorSpec:
        """The motor of ``joint``: its table over ``[default]``.

        Raises:
            ConfigFileError: Naming the joint and the required key neither table gives.
        """
        values = {**self.default, **self.joints.get(joint, {})}
        missing = [k for k in REQUIRED if k not in values]
        if missing:
            raise ConfigFileError(f"{self.source}: joint {joint!r} has no {', '.join(missing)} "
                                  "(give them in [default] or [joint." + joint + "])")
        values.setdefault("back_emf_v_s_per_rad", values["torque_constant_nm_per_a"])
        motor = MotorSpec(**values)
        _check_joint_side(f"{self.source}: joint {joint!r}", motor)
        return motor


def _check_joint_side(where: str, m: MotorSpec) -> None:
    """Refuse a motor whose values at the joint overflow (eqs 9-12: N K i_max, N K U / R, N^2 I, N^2 B, with
    K = sqrt(Kt Ke)); each value alone was finite, but the model built from them would hold inf."""
    k = math.sqrt(m.torque_constant_nm_per_a * m.back_emf_v_s_per_rad)
    n = m.gear
    side = (n * k * m.current_limit_a, n * k * m.voltage_v / m.resistance_ohm, n * n * m.rotor_inertia_kg_m2,
            n * n * m.rotor_friction_nm_s_per_rad, n * k)
    if not all(math.isfinite(v) for v in side):
        raise ConfigFileError(f"{where}: its values at the joint (N K i_max, N K U / R, N^2 I, N^2 B) are not "
                              f"finite with gear N = {n:g} and K = {k:g} N m/A: give a motor and gear of realistic "
                              "size")


def _motor_table(source: str, at: str, table: Any) -> dict[str, float]:
    check_keys(source, table, REQUIRED + OPTIONAL, at=at)
    return {k: number(f"{source}: {at}.{k}", v, minimum=0.0, strict=k in _STRICT) for k, v in table.items()}


def parse_datasheet(doc: dict[str, Any], source: str = "datasheet") -> Datasheet:
    """Validate a datasheet document (module docstring).

    Raises:
        ConfigFileError: On an unknown table or key, or a value that is not a finite number in range.
    """
    check_keys(source, doc, ("default", "joint"))
    default = _motor_table(source, "default", doc.get("default", {}))
    tables = doc.get("joint", {})
    if not isinstance(tables, dict):
        raise ConfigFileError(f"{source}: joint must be tables [joint.<name>], got {tables!r}")
    joints = {name: _motor_table(source, f"joint.{name}", table) for name, table in tables.items()}
    return Datasheet(source=source, default=default, joints=joints)


def load_datasheet(path: str | Path) -> Datasheet:
    """Read and validate a datasheet file.

    Raises:
        ConfigFileError: If it is not TOML, or malformed, naming the file and the key (exit 2).
        InputFileError: If it is missing or unreadable, naming the file (exit 1).
    """
    return parse_datasheet(read_toml(path, "motor datasheet"), source=str(path))


def attach_motors(spec: mujoco.MjSpec, sheet: Datasheet) -> mujoco.MjSpec:
    """Remove every actuator of ``spec`` and add one dcmotor per hinge or slide joint (in place; returned).

    Raises:
        ConfigFileError: If the datasheet names a joint the model does not have, or leaves a joint's
            required value out.
    """
    one_dof = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
    names = [j.name for j in spec.joints]
    unknown = sorted(set(sheet.joints) - set(names))
    if unknown:
        raise ConfigFileError(f"{sheet.source}: the model has no joint {unknown[0]!r}; its joints are {names}")
    for actuator in list(spec.actuators):
        spec.delete(actuator)
    for joint in spec.joints:
        if joint.type not in one_dof:
            continue  # the controllers' Robot refuses the model, naming this joint
        if not joint.name:
            raise ConfigFileError(f"{sheet.source}: the model has a joint without a name; name every joint")
        _add_dcmotor(spec, joint.name, sheet.motor(joint.name), sheet.source)
    return spec


def _add_dcmotor(spec: mujoco.MjSpec, joint: str, motor: MotorSpec, source: str) -> None:
    """One voltage-driven dcmotor on ``joint`` with the datasheet's values (a value MuJoCo refuses, such as a
    K = sqrt(Kt Ke) that underflows to 0, as a :class:`ConfigFileError` naming ``source`` and the joint)."""
    act = spec.add_actuator(name=f"dc_{joint}", target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    try:
        act.set_to_dcmotor(motorconst=[motor.torque_constant_nm_per_a, motor.back_emf_v_s_per_rad],
                           resistance=motor.resistance_ohm, saturation=[0.0, motor.current_limit_a, 0.0],
                           inductance=[motor.inductance_h, 0.0])
    except ValueError as exc:
        raise ConfigFileError(f"{source}: joint {joint!r}: {exc}") from None
    act.gear[0] = motor.gear
    act.ctrlrange = [-motor.voltage_v, motor.voltage_v]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.armature = motor.rotor_inertia_kg_m2
    act.damping = [motor.rotor_friction_nm_s_per_rad, 0.0, 0.0]
