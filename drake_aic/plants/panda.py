"""A simulated Franka Emika Panda (7 DoF arm) as Drake systems, built offline.

The model
---------
The kinematics and inertias come from the Panda URDF shipped by the PyPI package
``example-robot-data`` (its Panda part is franka_ros's Apache-2.0 description);
see :func:`panda_urdf_path`. Nothing is downloaded and Drake's ``Parser`` is not
used: in drake 1.51.1 merely *constructing* a ``Parser`` raises under
``DRAKE_ALLOW_NETWORK=none`` (its default PackageMap registers the remote
package ``drake_models`` and fails fast when networking is denied and the
package is not in the download cache). Instead the URDF is read with
``xml.etree`` and its links and joints are added one by one the way Drake's
URDF parser adds them (a test checks the result against ``Parser`` on the same
edited URDF: same mass matrix, gravity and bias terms, limits, damping and
frames). What differs from the URDF:

* no ``<collision>`` or ``<visual>`` geometry is added. Drake refuses the
  ``.stl`` collision meshes and cannot draw the ``.dae`` visual meshes (both
  are ``package://`` URIs). **What is lost:** the plant has no geometry at all,
  so there is no contact (no self-collision, no collision with a table or an
  object; the arm moves through everything) and nothing to show in Meshcat or
  any other visualiser beyond frames. The SceneGraph added with the plant is
  empty. Inertias are unaffected (they come from ``<inertial>``), so free-space
  dynamics are complete.
* the two prismatic finger joints are welded (fingers fixed to the hand at zero
  opening; their masses stay on the hand), and ``<mimic>`` and
  ``<safety_controller>`` are ignored. The plant has exactly 7 DoF
  (nq = nv = 7), one per arm joint, in the order panda_joint1 ... panda_joint7
  (:data:`PANDA_JOINT_NAMES`). The joints keep the URDF's position and velocity
  limits and its small viscous damping (0.003 N·m·s/rad); Drake's discrete
  solver enforces the position limits. The default joint angles are
  :data:`PANDA_HOME` (the URDF's zero lies outside joint 4's limits).
* ``panda_link0`` is welded to the world; gravity is on (Drake's default,
  -9.81 m/s² along world z).

The URDF has no transmissions, so a :class:`JointActuator` is added to each arm
joint with Franka's published effort limits :data:`PANDA_EFFORT_LIMITS`
(87, 87, 87, 87, 12, 12, 12 N·m).

Effort limits in Drake 1.51: the discrete MultibodyPlant itself clamps the
actuation input of every JointActuator to ``±effort_limit()`` (with or without
PD gains, SAP and TAMSI alike; the ``net_actuation`` output reports the clamped
value). This was checked by experiment with drake 1.51.1: a 1000 N·m request on
joint 7 is applied as 12 N·m. It follows Drake's change "Enforce effort limits
in all plant modes" (RobotLocomotion/drake#24110, #24115); older Drake
documentation says the limits are only bookkeeping unless PD controllers are
defined. The :class:`TorqueLimiter` below clamps first anyway, so what the plant
receives is already within limits, its clamp never acts, and the limiter's
counts say how often the limits were reached.

Payload
-------
``payload_mass > 0`` adds a body named ``payload``: a solid sphere of that mass
and 1 cm radius (a near point mass with a tiny but valid rotational inertia,
2/5·m·r²), welded to the flange frame ``panda_link8`` at
:data:`PAYLOAD_OFFSET_IN_FLANGE` = 0.1034 m along the flange z axis. That is the
hand's TCP (``panda_hand_tcp``), between the fingertips, where a grasped object
sits. Only the *true* plant carries the payload.

Gravity compensation (what :func:`add_panda` builds)
----------------------------------------------------
The Franka control interface adds its own gravity compensation on top of the
user's torque; :func:`add_panda` models that::

    controller torque ─▶ torque_sum (Adder) ─▶ torque_limiter ─▶ plant actuation
                            ▲                                         │
    gravity_compensation ───┘ ◀── plant state [q; v] ─────────────────┘

``gravity_compensation`` is ``InverseDynamics(nominal_plant, kGravityCompensation)``,
whose output is ``-τ_g(q)`` of a *nominal* model: a second plant built by
:func:`make_panda_plant` with no payload. It does not know the payload, so a
payload is an uncompensated disturbance (it makes the arm sag), as in the
paper's payload experiment. Without a payload and with zero controller torque
the arm holds still: the measured drift over 2 s at ``PANDA_HOME`` is 0.0 rad
(the compensation cancels gravity exactly in floating point).

The torque limiter (Franka's published limits: effort 87/12 N·m, rate
1000 N·m/s) acts on the *sum*, i.e. on the total joint torque command. Its
initial "last torque" is, by default, set at ``Simulator.Initialize()`` to the
gravity compensation torque at the initial state (an initialization event
reading the ``initial_torque`` input, wired to ``gravity_compensation``), so an
arm starting at rest is not rate-limited on its first step: a zero controller
torque gives exactly the gravity torque from t = 0, and the controller's own
torque then ramps up at most at the rate limit from there, as on the robot,
where the user torque starts from zero. Pass ``initial_torque=`` to
:func:`add_panda` to fix it instead, or call :func:`set_initial_torque` after
``Simulator.Initialize()``.
"""

from __future__ import annotations

import importlib.metadata
import math
import re
import sys
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    ApplyMultibodyPlantConfig,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame_,
    RevoluteJoint_,
    RotationalInertia,
    SpatialInertia,
    WeldJoint_,
)
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder
from drake_aic.plants import PlantPorts
from drake_aic.plants.franka_effects import IDEAL, FrankaEffects, add_franka_effects, compensation_model
from drake_aic.plants.torque_limiter import PANDA_TORQUE_RATE_LIMIT, TorqueLimiter, _as_float, check_time_step

__all__ = [
    "PANDA_EFFORT_LIMITS",
    "PANDA_HOME",
    "PANDA_JOINT_NAMES",
    "PANDA_MAX_PAYLOAD",
    "PAYLOAD_OFFSET_IN_FLANGE",
    "add_panda",
    "make_panda_plant",
    "panda_urdf_path",
]

#: Names of the 7 arm joints, in the plant's q/v/actuation order.
PANDA_JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))

#: Franka's published joint torque limits (N·m), joints 1..7.
PANDA_EFFORT_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
PANDA_EFFORT_LIMITS.flags.writeable = False

#: Franka's maximum payload (kg).
PANDA_MAX_PAYLOAD = 3.0

#: A non-singular rest configuration (rad), well inside the joint limits.
PANDA_HOME = np.array([0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4])
PANDA_HOME.flags.writeable = False

#: Where the payload sits, in the flange frame panda_link8 (m): the hand's TCP.
PAYLOAD_OFFSET_IN_FLANGE = np.array([0.0, 0.0, 0.1034])
PAYLOAD_OFFSET_IN_FLANGE.flags.writeable = False

_PAYLOAD_RADIUS = 0.01  # m; sphere radius giving the payload a tiny rotational inertia
_FLANGE_FRAME = "panda_link8"
_URDF_RELATIVE = Path("cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf")


# --------------------------------------------------------------------------- model


def panda_urdf_path() -> str:
    """Path of ``panda.urdf`` inside the installed ``example-robot-data`` package.

    Looks in the package's installed file list (``importlib.metadata``), then in
    the interpreter's site-packages directories and ``sys.path``.

    Raises:
        FileNotFoundError: if the package (or the file) is not installed.
    """
    candidates: list[Path] = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        for f in dist.files or ():
            if str(f).replace("\\", "/").endswith(str(_URDF_RELATIVE)):
                candidates.append(Path(dist.locate_file(f)))
    except importlib.metadata.PackageNotFoundError:
        pass
    roots = [sysconfig.get_paths().get(k) for k in ("purelib", "platlib")] + list(sys.path)
    candidates += [Path(r) / _URDF_RELATIVE for r in roots if r]
    for c in candidates:
        if c.is_file():
            return str(c.resolve())
    raise FileNotFoundError(
        "panda.urdf not found: install the PyPI package 'example-robot-data' "
        f"(expected <site-packages>/{_URDF_RELATIVE.as_posix()})"
    )


def _panda_urdf_text() -> str:
    """The Panda URDF text edited for Drake's Parser: no meshes, fingers welded.

    Not used to build the plant (Drake's ``Parser`` cannot be constructed under
    ``DRAKE_ALLOW_NETWORK=none``, see the module doc); kept so that tests can
    check :func:`make_panda_plant` against Drake's own URDF parser.
    """
    text = Path(panda_urdf_path()).read_text()
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = re.sub(r"<safety_controller\b[^>]*/>", "", text)
    text = re.sub(r"<mimic\b[^>]*/>", "", text)
    text, n_fingers = re.subn(
        r'(<joint\s+name="panda_finger_joint[12]"\s+type=)"prismatic"', r'\1"fixed"', text
    )
    if n_fingers != 2 or "package://" in text:
        raise RuntimeError(f"unexpected panda.urdf layout at {panda_urdf_path()}")
    return text


def _floats(text: str | None, default: str) -> np.ndarray:
    return np.array([float(v) for v in (text if text is not None else default).split()])


def _origin(element) -> RigidTransform:
    """X_PC of a URDF <origin> child of ``element`` (identity if absent)."""
    o = element.find("origin") if element is not None else None
    if o is None:
        return RigidTransform()
    return RigidTransform(RollPitchYaw(_floats(o.get("rpy"), "0 0 0")), _floats(o.get("xyz"), "0 0 0"))


def _link_inertia(link) -> SpatialInertia:
    """The link's spatial inertia about its frame origin, expressed in its frame."""
    inertial = link.find("inertial")
    if inertial is None:
        return SpatialInertia.Zero()
    mass = float(inertial.find("mass").get("value"))
    if mass == 0.0:  # massless frames (panda_link8, panda_hand_tcp)
        return SpatialInertia.Zero()
    X_BBi = _origin(inertial)
    i = {k: float(inertial.find("inertia").get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    I_BiBcm_Bi = RotationalInertia(i["ixx"], i["iyy"], i["izz"], i["ixy"], i["ixz"], i["iyz"])
    I_BBcm_B = I_BiBcm_Bi.ReExpress(X_BBi.rotation())
    return SpatialInertia.MakeFromCentralInertia(mass, X_BBi.translation(), I_BBcm_B)


def _add_panda_model(plant: MultibodyPlant):
    """Adds the Panda from the URDF's kinematics and inertias, as Drake's URDF
    parser would (frames, limits, damping), but with no geometry, the finger
    joints welded, and no Parser (hence no PackageMap and no network)."""
    root = ET.parse(panda_urdf_path()).getroot()
    model = plant.AddModelInstance("panda")
    bodies = {
        link.get("name"): plant.AddRigidBody(link.get("name"), model, _link_inertia(link))
        for link in root.findall("link")
    }
    for joint in root.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        parent = bodies[joint.find("parent").get("link")]
        child = bodies[joint.find("child").get("link")]
        X_PJ = _origin(joint)
        if kind == "fixed" or name.startswith("panda_finger_joint"):
            plant.AddJoint(WeldJoint_[float](name, parent.body_frame(), child.body_frame(), X_PJ))
            continue
        if kind != "revolute":
            raise RuntimeError(f"unexpected joint type {kind!r} for {name} in {panda_urdf_path()}")
        frame_on_parent = plant.AddFrame(FixedOffsetFrame_[float](f"{name}_parent", parent.body_frame(), X_PJ))
        dynamics = joint.find("dynamics")
        damping = float(dynamics.get("damping", "0")) if dynamics is not None else 0.0
        revolute = plant.AddJoint(
            RevoluteJoint_[float](
                name, frame_on_parent, child.body_frame(), _floats(joint.find("axis").get("xyz"), "1 0 0"), damping
            )
        )
        limit = joint.find("limit")
        revolute.set_position_limits([float(limit.get("lower"))], [float(limit.get("upper"))])
        velocity = float(limit.get("velocity"))
        revolute.set_velocity_limits([-velocity], [velocity])
    return model


def _check_payload(payload_mass) -> float:
    m = _as_float(payload_mass)
    if not (math.isfinite(m) and 0.0 <= m <= PANDA_MAX_PAYLOAD):
        raise ValueError(
            f"payload_mass must be finite and in [0, {PANDA_MAX_PAYLOAD:g}] kg "
            f"(the Panda's maximum payload), got {payload_mass!r}"
        )
    return m


def make_panda_plant(
    *, time_step: float = 1e-3, payload_mass: float = 0.0, builder: DiagramBuilder | None = None
) -> MultibodyPlant:
    """Builds the finalized 7-DoF Panda MultibodyPlant (discrete, offline).

    Args:
        time_step: the plant's discrete period (s), > 0.
        payload_mass: mass (kg) of a payload welded at the hand's TCP, in
            [0, 3]; 0 adds no payload body.
        builder: if given, the plant (and a SceneGraph, with no geometry) is
            added to it with ``AddMultibodyPlant``, under the name ``plant``.

    Returns:
        The finalized plant: nq = nv = 7, 7 JointActuators with effort limits
        :data:`PANDA_EFFORT_LIMITS`, link0 welded to the world, gravity on.
        Drake 1.51's discrete plant clamps actuation to those limits itself.

    Raises:
        ValueError: bad ``time_step`` or ``payload_mass`` (the message names it).
    """
    h = check_time_step(time_step)
    m = _check_payload(payload_mass)
    # Live (unsampled) output ports: every block and the plant read the same pre-step state at t_k.
    config = MultibodyPlantConfig(time_step=h, use_sampled_output_ports=False)
    if builder is not None:
        plant, _ = AddMultibodyPlant(config, builder)
    else:
        plant = MultibodyPlant(time_step=h)
        ApplyMultibodyPlantConfig(config, plant)
    model = _add_panda_model(plant)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", model))
    for name, limit, q_home in zip(PANDA_JOINT_NAMES, PANDA_EFFORT_LIMITS, PANDA_HOME):
        joint = plant.GetJointByName(name, model)
        joint.set_default_angle(float(q_home))
        plant.AddJointActuator(name, joint, float(limit))
    if m > 0.0:
        payload = plant.AddRigidBody(
            "payload", model, SpatialInertia.SolidSphereWithMass(m, _PAYLOAD_RADIUS)
        )
        plant.WeldFrames(
            plant.GetFrameByName(_FLANGE_FRAME, model),
            payload.body_frame(),
            RigidTransform(PAYLOAD_OFFSET_IN_FLANGE),
        )
    plant.Finalize()
    assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 7
    return plant


# ------------------------------------------------------------------------ assembly


def add_panda(
    builder: DiagramBuilder,
    *,
    time_step: float = 1e-3,
    payload_mass: float = 0.0,
    initial_torque=None,
    effects: FrankaEffects = IDEAL,
) -> PlantPorts:
    """Adds the Panda with gravity compensation and Franka's torque limits to ``builder``.

    Systems added (by name): ``plant`` (true plant, with the payload, plus a
    geometry-free ``scene_graph``), ``gravity_compensation`` (InverseDynamics in
    gravity-compensation mode on a payload-free nominal plant, fed by the true
    plant's state), ``torque_sum`` (Adder: input 0 = controller torque, input
    1 = gravity compensation) and ``torque_limiter`` (:class:`TorqueLimiter`,
    between the sum and the plant's actuation input).

    Args:
        builder: the diagram builder.
        time_step: discrete period (s) of the plant and of the limiter.
        payload_mass: payload (kg) at the hand's TCP in [0, 3], unknown to the
            gravity compensation.
        initial_torque: the limiter's initial last-torque (7). ``None`` (the
            default) sets it at ``Simulator.Initialize()`` to the gravity
            compensation torque at the initial state, so an arm at rest is not
            rate-limited on its first step.
        effects: the real robot's imperfections (:class:`FrankaEffects`;
            default :data:`IDEAL`, none). Those that are on add their blocks
            (``torque_filter``, ``command_delay`` before ``torque_sum``;
            ``joint_friction`` on the plant) and change the compensation's
            model, see :mod:`drake_aic.plants.franka_effects`.

    Returns:
        PlantPorts with ``actuation`` = the controller-torque input (7): the
        Adder's, or the first effect block's,
        ``state`` = the plant's [q; v] (14), ``num_joints`` = 7, and reports
        ``torque_limit_counts`` (limiter ``limit_counts``, 14) and
        ``torque_command`` (limiter ``torque``, 7: what the plant receives).
    """
    h = check_time_step(time_step)
    _check_payload(payload_mass)
    plant = make_panda_plant(time_step=h, payload_mass=payload_mass, builder=builder)
    # --- the real robot's imperfections (franka_effects.py): the compensation's model ...
    nominal = compensation_model(make_panda_plant(time_step=h, payload_mass=0.0), effects)
    n = plant.num_actuators()

    gravity = InverseDynamics(nominal, InverseDynamics.InverseDynamicsMode.kGravityCompensation)
    # pydrake's InverseDynamics keeps only a C++ pointer to its plant (no
    # keep-alive): without this reference the nominal plant is garbage
    # collected and the first evaluation segfaults.
    gravity._nominal_plant = nominal
    builder.AddNamedSystem("gravity_compensation", gravity)
    torque_sum = builder.AddNamedSystem("torque_sum", Adder(2, n))
    limiter = builder.AddNamedSystem(
        "torque_limiter",
        TorqueLimiter(
            PANDA_EFFORT_LIMITS,
            rate_limit=PANDA_TORQUE_RATE_LIMIT,
            time_step=h,
            initial_torque=initial_torque,
            initial_torque_input=initial_torque is None,
        ),
    )
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port_estimated_state())
    builder.Connect(gravity.get_output_port_generalized_force(), torque_sum.get_input_port(1))
    builder.Connect(torque_sum.get_output_port(), limiter.get_torque_request_input_port())
    builder.Connect(limiter.get_torque_output_port(), plant.get_actuation_input_port())
    if initial_torque is None:
        builder.Connect(gravity.get_output_port_generalized_force(), limiter.get_initial_torque_input_port())
    # ... and the blocks on the controller torque and on the joints (none for the ideal robot).
    command_input, command_output = add_franka_effects(builder, effects, plant=plant, time_step=h)
    if command_output is not None:
        builder.Connect(command_output, torque_sum.get_input_port(0))
    return PlantPorts(
        plant=plant,
        actuation=command_input if command_input is not None else torque_sum.get_input_port(0),
        state=plant.get_state_output_port(),
        num_joints=n,
        reports={
            "torque_limit_counts": limiter.get_limit_counts_output_port(),
            "torque_command": limiter.get_torque_output_port(),
        },
    )
