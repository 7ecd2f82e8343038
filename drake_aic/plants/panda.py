"""A simulated Franka Emika Panda (7 DoF arm) as Drake systems, loaded by Drake's Parser.

The model
---------
The kinematics, inertias and meshes come from the Panda URDF shipped by the PyPI
package ``example-robot-data`` (its Panda part is franka_ros's Apache-2.0
description). :func:`drake_aic.plants.meshes.panda_description` converts its meshes
once into a user cache folder (Drake refuses the ``.stl`` collision meshes) and
writes the URDF that Drake's ``Parser`` loads through a PackageMap entry, offline
(:func:`drake_aic.network.offline_parser`). What differs from the URDF as shipped:

* the two prismatic finger joints are fixed (fingers closed, their masses on the
  hand). The plant has exactly 7 DoF (nq = nv = 7), one per arm joint, in the order
  panda_joint1 ... panda_joint7 (:data:`PANDA_JOINT_NAMES`). The joints keep the
  URDF's position and velocity limits and its small viscous damping
  (0.003 N·m·s/rad); Drake's discrete solver enforces the position limits. The
  default joint angles are :data:`PANDA_HOME` (the URDF's zero lies outside joint
  4's limits).
* the meshes are Wavefront OBJ copies of the shipped ones: visual meshes with their
  materials, collision meshes (Drake uses their convex hulls). Collisions between
  link pairs that the model's SRDF declares unable to collide (MoveIt's
  ``disable_collisions``: adjacent, never or always in contact) are filtered, as a
  MoveIt user of this description would have them. The tasks stay in free space:
  ``tests/test_panda_plant.py`` checks with SceneGraph's query that no task goal puts
  the arm in self-collision.
* ``panda_link0`` is welded to the world; gravity is on (-9.81 m/s² along world z).

The URDF has no transmissions, so a :class:`JointActuator` is added to each arm
joint with Franka's published effort limits :data:`PANDA_EFFORT_LIMITS`
(87, 87, 87, 87, 12, 12, 12 N·m). Geometry is registered only when the plant has a
SceneGraph (a plant made with a ``builder``); the nominal plant of the gravity
compensation has none. The dynamics equal those of the earlier hand-built loader to
the last digit (``tests/data/panda_reference.json``).

Effort limits in Drake 1.51: the discrete MultibodyPlant itself clamps the
actuation input of every JointActuator to ``±effort_limit()`` (Drake's "Enforce
effort limits in all plant modes", RobotLocomotion/drake#24110, #24115). The
:class:`TorqueLimiter` clamps first anyway, so what the plant receives is already
within limits, its clamp never acts, and the limiter's counts say how often the
limits were reached.

Payload
-------
``payload_mass > 0`` adds a body named ``payload``: a solid sphere of that mass
and 1 cm radius (a near point mass with a tiny but valid rotational inertia,
2/5·m·r²), welded to the flange frame ``panda_link8`` at
:data:`PAYLOAD_OFFSET_IN_FLANGE` = 0.1034 m along the flange z axis: the hand's TCP
(``panda_hand_tcp``), between the fingertips, where a grasped object sits. It is
drawn as a 4 cm orange sphere (visual only). Only the *true* plant carries it.

Gravity compensation (what :func:`add_panda` builds)
----------------------------------------------------
The Franka control interface adds its own gravity compensation on top of the
user's torque; :func:`add_panda` models that (the loop every arm shares,
:func:`drake_aic.plants.compensation.add_compensated_actuation`)::

    controller torque ─▶ torque_sum (Adder) ─▶ torque_limiter ─▶ plant actuation
                            ▲                                         │
    gravity_compensation ───┘ ◀── plant state [q; v] ─────────────────┘

``gravity_compensation`` is ``InverseDynamics(nominal_plant, kGravityCompensation)``,
whose output is ``-τ_g(q)`` of a *nominal* model: a second plant built by
:func:`make_panda_plant` with no payload and no geometry, owned by the diagram
through a ``SharedPointerSystem`` named ``nominal_plant``. It does not know the
payload, so a payload is an uncompensated disturbance (it makes the arm sag), as
in the paper's payload experiment. Without a payload and with zero controller
torque the arm holds still (drift over 2 s at ``PANDA_HOME``: 0.0 rad).

The torque limiter (Franka's published limits: effort 87/12 N·m, rate
1000 N·m/s; :mod:`drake_aic.plants.torque_limiter`) acts on the *sum*, i.e. on the
total joint torque command. Its initial "last torque" is, by default, set at
``Simulator.Initialize()`` to the gravity compensation torque at the initial state
(an initialization event reading the ``initial_torque`` input, wired to
``gravity_compensation``), so an arm starting at rest is not rate-limited on its
first step. Pass ``initial_torque=`` to :func:`add_panda` to fix it instead, or
call :func:`~drake_aic.plants.torque_limiter.set_initial_torque` after
``Simulator.Initialize()``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, ApplyMultibodyPlantConfig, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from drake_aic.network import offline_parser
from drake_aic.plants import PlantPorts
from drake_aic.plants.compensation import add_compensated_actuation
from drake_aic.plants.franka_effects import (
    IDEAL, FrankaEffects, add_franka_effects, apply_reflected_inertia, compensation_model,
)
from drake_aic.plants.meshes import PACKAGE, panda_description, panda_source_dir
from drake_aic.plants.torque_limiter import PANDA_TORQUE_RATE_LIMIT, _as_float, check_time_step

__all__ = [
    "PANDA_EFFORT_LIMITS",
    "PANDA_HOME",
    "PANDA_JOINT_NAMES",
    "PANDA_MAX_PAYLOAD",
    "PAYLOAD_OFFSET_IN_FLANGE",
    "GEOMETRY",
    "ConfigureParser",
    "add_panda",
    "make_panda_ghost",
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
_PAYLOAD_DRAWN_RADIUS = 0.04  # m; the sphere drawn for it (visual only)
_FLANGE_FRAME = "panda_link8"


# --------------------------------------------------------------------------- model


def panda_urdf_path() -> str:
    """Path of the Drake-ready ``panda.urdf`` (converted meshes; see :mod:`~drake_aic.plants.meshes`).

    Its meshes are ``package://drake_aic_panda/...`` URLs: register the package with
    :func:`ConfigureParser` before ``parser.AddModels(panda_urdf_path())``. The model has
    no transmissions (add a ``JointActuator`` per joint, e.g. with
    :data:`PANDA_EFFORT_LIMITS`) and its link0 is free (weld it to the world)."""
    return str(panda_description() / "panda.urdf")


def ConfigureParser(parser) -> None:
    """Adds the package ``drake_aic_panda`` (the converted Panda description,
    :data:`~drake_aic.plants.meshes.PACKAGE`) to ``parser``'s PackageMap, as manipulation's
    ``ConfigureParser`` does for its models, so that ``parser.AddModels(panda_urdf_path())``
    finds the meshes. Converts the meshes on first use; downloads nothing."""
    parser.package_map().Add(PACKAGE, str(panda_description()))


def _add_panda_model(plant: MultibodyPlant, urdf: str = "panda.urdf", *, name: str | None = None, rgba=None):
    """Parses the converted Panda into ``plant`` (offline) and welds link0 to the world.

    ``name`` renames the model instance; ``rgba`` draws every visual in that colour.
    """
    folder = panda_description()
    parser = offline_parser(plant)
    ConfigureParser(parser)
    if rgba is None:
        (model,) = parser.AddModels(file_name=str(folder / urdf))
    else:
        tree = ET.parse(folder / urdf)
        for visual in tree.getroot().iter("visual"):
            ET.SubElement(ET.SubElement(visual, "material"), "color", rgba=" ".join(f"{c:g}" for c in rgba))
        (model,) = parser.AddModelsFromString(ET.tostring(tree.getroot(), encoding="unicode"), "urdf")
    if name is not None:
        plant.RenameModelInstance(model, name)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0", model))
    return model


def _filter_srdf_collisions(plant: MultibodyPlant, scene_graph, model) -> None:
    """Excludes the link pairs the model's SRDF lists under <disable_collisions>."""
    srdf = ET.parse(panda_source_dir() / "srdf" / "panda.srdf").getroot()
    declaration = CollisionFilterDeclaration()
    for pair in srdf.iter("disable_collisions"):
        a, b = (plant.GetBodyByName(pair.get(k), model) for k in ("link1", "link2"))
        declaration.ExcludeBetween(
            GeometrySet(plant.GetCollisionGeometriesForBody(a)), GeometrySet(plant.GetCollisionGeometriesForBody(b))
        )
    scene_graph.collision_filter_manager().Apply(declaration)


def _check_payload(payload_mass) -> float:
    m = _as_float(payload_mass)
    if not (math.isfinite(m) and 0.0 <= m <= PANDA_MAX_PAYLOAD):
        raise ValueError(
            f"payload_mass must be finite and in [0, {PANDA_MAX_PAYLOAD:g}] kg "
            f"(the Panda's maximum payload), got {payload_mass!r}"
        )
    return m


#: What a Panda plant registers with SceneGraph: nothing (no SceneGraph), its visual
#: meshes (to be drawn), or visual and collision meshes (SceneGraph's queries and contact).
GEOMETRY = ("none", "visual", "collision")


def make_panda_plant(
    *, time_step: float = 1e-3, payload_mass: float = 0.0, builder: DiagramBuilder | None = None,
    geometry: str = "collision",
) -> MultibodyPlant:
    """Builds the finalized 7-DoF Panda MultibodyPlant (discrete), with Drake's Parser.

    Args:
        time_step: the plant's discrete period (s), > 0.
        payload_mass: mass (kg) of a payload welded at the hand's TCP, in
            [0, 3]; 0 adds no payload body.
        builder: if given, the plant is added to it (name ``plant``), with a
            SceneGraph (``scene_graph``, via ``AddMultibodyPlant``) unless
            ``geometry`` is ``none``; without one the plant has no geometry.
        geometry: with a builder, one of :data:`GEOMETRY`: ``collision`` registers
            the visual and the collision meshes (SRDF collision filters applied),
            ``visual`` the visual meshes only, ``none`` no SceneGraph at all. The
            dynamics are the same in free space; each step of a plant with collision
            geometry pays for SceneGraph's contact queries (``drake-aic bench``).

    Returns:
        The finalized plant: nq = nv = 7, 7 JointActuators with effort limits
        :data:`PANDA_EFFORT_LIMITS`, link0 welded to the world, gravity on.

    Raises:
        ValueError: bad ``time_step`` or ``payload_mass`` (the message names it).
    """
    h = check_time_step(time_step)
    m = _check_payload(payload_mass)
    if geometry not in GEOMETRY:
        raise ValueError(f"geometry: '{geometry}' is unknown; allowed: {list(GEOMETRY)}")
    # Live (unsampled) output ports: every block and the plant read the same pre-step state at t_k.
    config = MultibodyPlantConfig(time_step=h, use_sampled_output_ports=False)
    scene_graph = None
    if builder is not None and geometry != "none":
        plant, scene_graph = AddMultibodyPlant(config, builder)
    else:
        plant = MultibodyPlant(time_step=h)
        ApplyMultibodyPlantConfig(config, plant)
        if builder is not None:
            builder.AddNamedSystem("plant", plant)
    model = _add_panda_model(plant, "panda_visual.urdf" if geometry == "visual" else "panda.urdf")
    for name, limit, q_home in zip(PANDA_JOINT_NAMES, PANDA_EFFORT_LIMITS, PANDA_HOME):
        joint = plant.GetJointByName(name, model)
        joint.set_default_angle(float(q_home))
        plant.AddJointActuator(name, joint, float(limit))
    if m > 0.0:
        payload = plant.AddRigidBody("payload", model, SpatialInertia.SolidSphereWithMass(m, _PAYLOAD_RADIUS))
        plant.WeldFrames(
            plant.GetFrameByName(_FLANGE_FRAME, model), payload.body_frame(), RigidTransform(PAYLOAD_OFFSET_IN_FLANGE)
        )
        if scene_graph is not None:
            plant.RegisterVisualGeometry(
                payload, RigidTransform(), Sphere(_PAYLOAD_DRAWN_RADIUS), "payload", [1.0, 0.55, 0.0, 1.0]
            )
    plant.Finalize()
    if scene_graph is not None and geometry == "collision":
        _filter_srdf_collisions(plant, scene_graph, model)
    if not plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 7:
        raise RuntimeError(f"expected a 7-DoF Panda from {panda_urdf_path()}, got nq = {plant.num_positions()}")
    return plant


def make_panda_ghost(scene_graph, name: str, rgba) -> MultibodyPlant:
    """A visual-only Panda registered with ``scene_graph`` under model instance ``name``.

    Not part of the dynamics: the caller feeds its joint angles to the SceneGraph
    through a ``MultibodyPositionToGeometryPose``. It is drawn with the coarse
    collision meshes, every one in ``rgba`` (translucent when its alpha is below 1),
    and has no proximity geometry, so no query or contact ever sees it.
    """
    plant = MultibodyPlant(time_step=0.0)
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    _add_panda_model(plant, "panda_ghost.urdf", name=name, rgba=rgba)
    plant.Finalize()
    return plant


#: Meshcat's camera for the Panda (m, world frame): the eye at the arm's front right, a
#: little above the shoulder, looking at the middle of its workspace.
CAMERA = {"camera_in_world": [1.15, -0.95, 0.85], "target_in_world": [0.3, 0.0, 0.4]}


def _set_camera(builder, meshcat, publish_period) -> None:
    meshcat.SetCameraPose(**CAMERA)


# ------------------------------------------------------------------------ assembly


def add_panda(
    builder: DiagramBuilder,
    *,
    time_step: float = 1e-3,
    payload_mass: float = 0.0,
    initial_torque=None,
    effects: FrankaEffects = IDEAL,
    geometry: str = "visual",
) -> PlantPorts:
    """Adds the Panda with gravity compensation and Franka's torque limits to ``builder``.

    Systems added (by name): ``plant`` (true plant, with the payload) and its
    ``scene_graph`` (the meshes), ``nominal_plant`` (a ``SharedPointerSystem`` owning
    the payload-free, geometry-free nominal plant), ``gravity_compensation``
    (InverseDynamics in gravity-compensation mode on the nominal plant, fed by the
    true plant's state), ``torque_sum`` (Adder: input 0 = controller torque, input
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
            ``joint_friction`` on the plant), change the compensation's
            model and give the true plant's actuators their reflected rotor
            inertia, see :mod:`drake_aic.plants.franka_effects`.
        geometry: what the plant registers with SceneGraph (:data:`GEOMETRY`):
            ``visual`` (the default: it can be drawn), ``collision`` (also the
            collision meshes, for SceneGraph's queries and contact) or ``none``.

    Returns:
        PlantPorts with ``actuation`` = the controller-torque input (7): the
        Adder's, or the first effect block's,
        ``state`` = the plant's [q; v] (14), ``num_joints`` = 7, and reports
        ``torque_limit_counts`` (limiter ``limit_counts``, 14) and
        ``torque_command`` (limiter ``torque``, 7: what the plant receives).
    """
    h = check_time_step(time_step)
    _check_payload(payload_mass)
    plant = make_panda_plant(time_step=h, payload_mass=payload_mass, builder=builder, geometry=geometry)
    apply_reflected_inertia(plant, effects)  # the true plant's motors (none on the ideal robot)
    # --- the real robot's imperfections (franka_effects.py): the compensation's model ...
    nominal = compensation_model(make_panda_plant(time_step=h, payload_mass=0.0), effects)

    torque_sum, limiter = add_compensated_actuation(
        builder, plant, nominal, effort_limits=PANDA_EFFORT_LIMITS, rate_limit=PANDA_TORQUE_RATE_LIMIT, time_step=h,
        initial_torque=initial_torque,
    )
    # ... and the blocks on the controller torque and on the joints (none for the ideal robot).
    command_input, command_output = add_franka_effects(builder, effects, plant=plant, time_step=h)
    if command_output is not None:
        builder.Connect(command_output, torque_sum.get_input_port(0))
    return PlantPorts(
        plant=plant,
        actuation=command_input if command_input is not None else torque_sum.get_input_port(0),
        state=plant.get_state_output_port(),
        num_joints=plant.num_actuators(),
        scene_graph=builder.GetSubsystemByName("scene_graph") if geometry != "none" else None,
        make_ghost=make_panda_ghost if geometry != "none" else None,
        draw_extras=_set_camera if geometry != "none" else None,
        reports={
            "torque_limit_counts": limiter.get_limit_counts_output_port(),
            "torque_command": limiter.get_torque_output_port(),
        },
    )
