"""Any arm from a URDF or SDF (drake_aic.plants.arm): the Panda through the generic path equals
today's Panda bit for bit, every shipped arm loads, simulates and is drawn, its goals are within
the limits and collision-free, and every mistake is one line naming the field.

Run under tests/conftest.py: DRAKE_ALLOW_NETWORK=none, so nothing may be fetched.
"""

import dataclasses
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from drake_aic.cli import main
from drake_aic.config import load_scenario, shipped_scenarios
from drake_aic.plants.arm import FIELD, add_arm, make_arm_plant
from drake_aic.plants.arm_checks import INERTIA_SLACK, check_pose, colliding_pairs
from drake_aic.plants.descriptions import example_robot_data_root
from drake_aic.plants.meshes import cache_root
from drake_aic.runs.diagram import build_diagram
from drake_aic.runs.simulate import simulate
from drake_aic.runs.targets import PANDA_GOALS, target_schedule

ARMS = [name for name in shipped_scenarios() if load_scenario(name).robot.plant == "arm"]
E = "package://example-robot-data/robots/"
UR = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]


def test_ships_at_least_four_arms_besides_the_panda_with_2_6_and_7_joints():
    others = [a for a in ARMS if "panda" not in a]
    assert len(others) >= 4, ARMS
    assert {2, 6, 7} <= {load_scenario(a).num_joints for a in others}


# ------------------------------------------------------------------ the Panda, two ways


@pytest.mark.parametrize("changes", [{"run.duration": 1.0}, {"run.duration": 0.5, "robot.payload_mass": 2.0}],
                         ids=["pick_and_place", "payload 2 kg"])
def test_panda_through_the_generic_path_equals_todays_panda_bit_for_bit(changes):
    today = simulate(load_scenario("panda", changes=changes))
    generic = simulate(load_scenario("panda_urdf", changes=changes))
    assert generic.scenario.robot.plant == "arm" and today.scenario.robot.plant == "panda"
    assert set(today.data) == set(generic.data)
    for key, value in today.data.items():
        assert np.array_equal(value, generic.data[key]), key
    assert today.summary["mae"] == generic.summary["mae"]


def test_panda_urdf_goals_are_the_baselines():
    s = load_scenario("panda_urdf")
    for name, goal in PANDA_GOALS.items():
        np.testing.assert_array_equal(s.robot.arm.goals[name], goal)
    np.testing.assert_array_equal(target_schedule(s)[1], target_schedule(load_scenario("panda"))[1])


# ------------------------------------------------------------------ the shipped arms


@pytest.mark.parametrize("arm", ARMS)
def test_drake_aic_simulate_runs_each_shipped_arm(arm, tmp_path):
    assert main(["simulate", arm, "--set", "run.duration=0.2", "--quiet", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "complete"
    n = load_scenario(arm).num_joints
    data = np.load(tmp_path / "trajectory.npz")
    assert data["q"].shape == (n, 201) and data["belief"].shape == (3 * n, 201)


@pytest.mark.parametrize("arm", ARMS)
def test_every_shipped_goal_is_within_the_limits_and_collision_free(arm):
    s = load_scenario(arm)  # loading checks them: this asserts what that check found
    plant = make_arm_plant(s.robot.arm)
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    poses = {**{f"goal {k}": np.broadcast_to(v, (s.num_joints,)) for k, v in s.robot.arm.goals.items()},
             "initial_position": s.per_joint("robot.initial_position"), "target": s.per_joint("task.target")}
    for name, q in poses.items():
        assert np.all((lower <= q) & (q <= upper)), (arm, name)
        assert colliding_pairs(s.robot.arm, q) == [], (arm, name)
    assert len(s.robot.arm.goals) >= 2


def test_the_collision_query_sees_collisions_of_a_folded_arm():
    ur10 = load_scenario("ur10").robot.arm
    folded = [0.0, -1.57, 3.1, -1.57, -1.57, 0.0]  # the elbow folds the forearm onto the upper arm
    assert ("forearm_link", "shoulder_link") in colliding_pairs(ur10, folded)


def test_joints_not_controlled_are_welded_and_the_base_of_a_floating_model_too():
    for arm, welded in (("z1", "jointGripper"), ("kinova", "j2s6s200_joint_finger_1")):
        s = load_scenario(arm)
        plant = make_arm_plant(s.robot.arm)
        assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == s.num_joints
        assert plant.GetJointByName(welded).num_velocities() == 0, arm
        assert not plant.GetFloatingBaseBodies()
        names = [plant.get_joint_actuator(a).joint().name() for a in plant.GetJointActuatorIndices()]
        assert names == list(s.robot.arm.joints)


def test_effort_limits_come_from_the_model_unless_given():
    ur10 = load_scenario("ur10").robot.arm
    limits = lambda plant: [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()]
    assert limits(make_arm_plant(ur10)) == [330.0, 330.0, 150.0, 54.0, 54.0, 54.0]  # the URDF's <limit effort>
    assert limits(make_arm_plant(dataclasses.replace(ur10, effort_limits=[20.0]))) == [20.0] * 6


def test_gravity_compensation_uses_the_same_model_and_holds_the_arm_still():
    from pydrake.systems.analysis import Simulator

    s = load_scenario("xarm7")
    builder = DiagramBuilder()
    ports = add_arm(builder, s.robot.arm)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = ports.plant.GetMyMutableContextFromRoot(context)
    q0 = s.per_joint("robot.initial_position")
    ports.plant.SetPositions(plant_context, q0)
    ports.actuation.FixValue(ports.actuation.get_system().GetMyMutableContextFromRoot(context), np.zeros(7))
    Simulator(diagram, context).AdvanceTo(1.0)
    assert np.max(np.abs(ports.plant.GetPositions(plant_context) - q0)) < 1e-6


def test_the_drake_ready_copy_lives_in_the_cache_and_has_only_meshes_drake_takes():
    from drake_aic.plants.arm import model_path, package_map
    from drake_aic.plants.descriptions import drake_ready

    s = load_scenario("ur10")
    folder = drake_ready(model_path(s.robot.arm), package_map(s.robot.arm))
    assert str(folder).startswith(str(cache_root()))
    for variant in ("model", "model_visual", "model_ghost"):
        text = (folder / f"{variant}.urdf").read_text()
        assert ".stl" not in text.lower() and ".dae" not in text.lower() and "package://" not in text


def test_visual_meshes_are_decimated_to_the_budget_and_collision_meshes_kept():
    """The qbrobotics 2-DoF arm's visual meshes (up to 44 328 triangles a file) made its replay
    page 70 MB, which headless Chromium did not draw within 2 × 120 s on a loaded machine; its
    visual mesh files now have at most VISUAL_TRIANGLE_BUDGET triangles each. The UR10's
    collision meshes, which contact and the pose checks use, keep every triangle."""
    import trimesh

    from drake_aic.plants.arm import model_path, package_map
    from drake_aic.plants.descriptions import VISUAL_TRIANGLE_BUDGET, drake_ready, resolve_uri

    s = load_scenario("twodofs")
    folder = drake_ready(model_path(s.robot.arm), package_map(s.robot.arm))
    visuals = sorted((folder / "visual").glob("*.obj"))
    assert visuals
    for obj in visuals:
        faces = sum(line.startswith("f ") for line in obj.read_text().splitlines())
        assert 0 < faces <= 1.01 * VISUAL_TRIANGLE_BUDGET, (obj.name, faces)  # decimation lands within 1 % of its target
    u = load_scenario("ur10")
    model, packages = model_path(u.robot.arm), package_map(u.robot.arm)
    folder = drake_ready(model, packages)
    collision = {}  # the model's own collision meshes, by file stem
    for mesh in ET.parse(model).getroot().iter("mesh"):
        if mesh.get("filename") and "collision" in mesh.get("filename"):
            path = resolve_uri(mesh.get("filename"), packages, model.parent, "test")
            collision.setdefault(path.stem, set()).add(path)
    for obj in sorted((folder / "collision").glob("*.obj")):
        (source,) = collision[obj.stem.split("_", 1)[1]]
        assert len(trimesh.load(obj, force="mesh").faces) == len(trimesh.load(source, force="mesh").faces), obj.name


def test_meshcat_draws_any_arm_with_the_belief_and_goal_ghosts():
    from drake_aic.network import local_meshcat

    aic = build_diagram(load_scenario("z1", changes={"run.duration": 0.1}), meshcat=local_meshcat())
    assert set(aic.ghosts) == {"goal", "belief"}
    for ghost in aic.ghosts.values():
        assert ghost.num_positions() == 6


# ------------------------------------------------------------------ mistakes, one line each


def _no_inertia_urdf(tmp_path):
    path = tmp_path / "no_inertia.urdf"
    path.write_text("""<?xml version="1.0"?>
<robot name="bare">
  <link name="base"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
  </inertial></link>
  <link name="arm"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
</robot>
""")
    return path


def _mistakes(tmp_path):
    bare = _no_inertia_urdf(tmp_path)
    return [
        (["simulate", "ur10", "--set", f"{FIELD}.model={bare}", "--set", f"{FIELD}.joints=[shoulder]",
          "--set", f"{FIELD}.goals={{}}", "--set", "task.target=[0.1]", "--set", "robot.initial_position=[0]"],
         [f"{FIELD}.model", "no_inertia.urdf", "link 'arm'", "no inertia"]),
        (["simulate", "ur10", "--set", f"{FIELD}.model={E}ur_description/urdf/ur5_robot.urdf"],
         [f"{FIELD}.model", "ur5_robot.urdf", "link 'wrist_1_link'", "implausible inertia", f"{INERTIA_SLACK:g} × m r²"]),
        (["simulate", "ur10", "--set", f"{FIELD}.joints=[shoulder_pan_joint, elbow_jiont]"],
         [f"{FIELD}.joints", "elbow_jiont", "not", "movable joints", "ur10_robot.urdf"]),
        (["simulate", "z1", "--set", "task.target=[0, 3.5, -1, 0, 0, 0]"],
         ["target:", "outside the joint limits", "joint2 = 3.5"]),
        (["simulate", "ur10", "--set", f"{FIELD}.goals.b=[0, -1.57, 3.1, -1.57, -1.57, 0]"],
         [f"{FIELD}.goals.b:", "in collision", "forearm_link"]),
        (["simulate", "ur10", "--set", "robot.initial_position=[0, -1.57, 3.1, -1.57, -1.57, 0]"],
         ["initial_position:", "in collision"]),
        (["simulate", "ur10", "--set", f"{FIELD}.model=package://nowhere/robot.urdf"],
         [f"{FIELD}.model", "'nowhere'", "package map"]),
        (["simulate", "kinova", "--set", f"{FIELD}.base=nobase"], [f"{FIELD}.base", "'nobase'", "not a frame"]),
        (["simulate", "twodofs", "--set", "task.kind=pick_and_place"], ["task.kind:", "pick_and_place", "center"]),
        (["simulate", "ur10", "--set", "robot.effects=franka_like"], ["robot.effects:", "panda"]),
    ]


@pytest.mark.parametrize("case", range(10))
def test_each_mistake_is_one_line_naming_the_field(tmp_path, capsys, case):
    argv, words = _mistakes(tmp_path)[case]
    rc = main(argv + ["--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not (tmp_path / "out" / "summary.json").exists()


def test_a_pose_of_the_wrong_size_names_the_field():
    with pytest.raises(ValueError, match=rf"^{FIELD}.goals.x: expected 1 value or 6"):
        check_pose(load_scenario("ur10").robot.arm, f"{FIELD}.goals.x", [0.0, 0.0])


def test_example_robot_data_is_found_offline():
    root = example_robot_data_root()
    assert root is not None and (root / "robots" / "ur_description").is_dir()
    assert not math.isnan(load_scenario("twodofs").num_joints)


def test_an_sdf_model_loads_through_the_same_path(tmp_path):
    """A two-link SDF arm (boxes, inertias): welded at its base, both joints controlled, limits
    and effort from the file, and gravity compensation holds it still."""
    from pydrake.systems.analysis import Simulator

    link = """<link name="{name}"><pose relative_to="{parent}">0 0 {z} 0 0 0</pose>
      <inertial><pose>0 0 0.15 0 0 0</pose><mass>1.0</mass>
        <inertia><ixx>0.0085</ixx><iyy>0.0085</iyy><izz>0.0017</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia>
      </inertial>
      <visual name="v"><pose>0 0 0.15 0 0 0</pose><geometry><box><size>0.1 0.1 0.3</size></box></geometry></visual>
      <collision name="c"><pose>0 0 0.15 0 0 0</pose><geometry><box><size>0.1 0.1 0.25</size></box></geometry></collision>
    </link>"""
    joint = """<joint name="{name}" type="revolute"><parent>{parent}</parent><child>{child}</child>
      <axis><xyz>0 1 0</xyz><limit><lower>-2</lower><upper>2</upper><effort>40</effort></limit></axis></joint>"""
    path = tmp_path / "two_link.sdf"
    path.write_text(f"""<?xml version="1.0"?><sdf version="1.9"><model name="two_link">
      <link name="base"><inertial><mass>1</mass><inertia><ixx>0.01</ixx><iyy>0.01</iyy><izz>0.01</izz></inertia>
      </inertial></link>
      {link.format(name="upper", parent="base", z=0.0)}{link.format(name="lower", parent="upper", z=0.35)}
      {joint.format(name="shoulder", parent="base", child="upper")}{joint.format(name="elbow", parent="upper", child="lower")}
    </model></sdf>""")
    robot = dataclasses.replace(load_scenario("twodofs").robot.arm, model=str(path), joints=["shoulder", "elbow"],
                                base="base", goals={"a": [0.5, -0.5]})
    builder = DiagramBuilder()
    ports = add_arm(builder, robot, geometry="collision")
    plant = ports.plant
    assert plant.num_positions() == 2 and not plant.GetFloatingBaseBodies()
    assert [plant.get_joint_actuator(a).effort_limit() for a in plant.GetJointActuatorIndices()] == [40.0, 40.0]
    np.testing.assert_array_equal(plant.GetPositionUpperLimits(), [2.0, 2.0])
    check_pose(robot, "goal", [0.5, -0.5])
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, [0.5, -0.5])
    ports.actuation.FixValue(ports.actuation.get_system().GetMyMutableContextFromRoot(context), np.zeros(2))
    Simulator(diagram, context).AdvanceTo(0.5)
    np.testing.assert_allclose(plant.GetPositions(plant_context), [0.5, -0.5], atol=1e-6)
