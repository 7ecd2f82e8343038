"""Meshcat: the viewer changes nothing in a run, the ghosts show the belief and the goal,
the replay is one standalone file, and a real (headless) browser draws the arm from it."""

import os

import numpy as np
import pytest
from drake_aic.viewer.browser import find_chromium, screenshot
from drake_aic.config import load_scenario
from drake_aic.runs.diagram import build_diagram
from drake_aic.network import local_meshcat
from drake_aic.plants.panda import CAMERA
from drake_aic.runs.simulate import simulate
from drake_aic.runs.targets import PANDA_GOALS
from drake_aic.runs.simulate import simulate_watched
from drake_aic.viewer.scene import ViewerConfig


@pytest.fixture(scope="module")
def meshcat():
    return local_meshcat()


def test_local_meshcat_leaves_the_network_policy_as_it_was(meshcat):
    assert os.environ["DRAKE_ALLOW_NETWORK"] == "none"
    assert meshcat.web_url().startswith("http://localhost:")


@pytest.mark.parametrize("plant, seconds", [("msd", 1.0), ("panda", 0.3)])
def test_watching_changes_nothing_in_the_run(meshcat, plant, seconds):
    """A watched run has the plant's visual geometry and the ghosts; an unwatched one has no
    geometry at all (no SceneGraph work per step). Every logged value is the same."""
    scenario = load_scenario(plant, [f"run.duration={seconds}", "aic.tau_inv=3"])
    plain = simulate(scenario)
    watched = simulate(scenario, meshcat=meshcat, viewer=ViewerConfig(realtime_rate=0.0))
    assert plain.data.keys() == watched.data.keys()
    for name in plain.data:
        np.testing.assert_array_equal(plain.data[name], watched.data[name], err_msg=name)


@pytest.mark.parametrize("plant", ["msd", "panda"])
def test_ghosts_are_posed_from_the_goal_and_the_belief(plant, meshcat):
    aic = build_diagram(load_scenario(plant), loggers=False, meshcat=meshcat)
    for name in ("goal_ghost", "belief_ghost", "goal_to_pose", "belief_to_pose", "meshcat_visualizer"):
        assert aic.diagram.HasSubsystemNamed(name), name
    context = aic.create_context()
    scene_graph = aic.plant_ports.scene_graph
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = scene_graph.model_inspector()
    real = aic.plant_ports.plant
    goal = PANDA_GOALS["center"] if plant == "panda" else np.array(aic.scenario.task.target)
    belief = aic.system("estimator").GetOutputPort("belief").Eval(aic.system("estimator").GetMyContextFromRoot(context))
    check = real.CreateDefaultContext()
    last_link = "panda_hand" if plant == "panda" else "mass"
    for ghost_name, angles in (("goal", goal), ("belief", belief[: aic.scenario.num_joints])):
        ghost = aic.ghosts[ghost_name]
        body = ghost.GetBodyByName(last_link)
        X_ghost = query.GetPoseInWorld(ghost.GetBodyFrameIdOrThrow(body.index()))
        real.SetPositions(check, angles)
        X_real = real.GetBodyByName(last_link).EvalPoseInWorld(check)
        np.testing.assert_allclose(X_ghost.GetAsMatrix4(), X_real.GetAsMatrix4(), atol=1e-12)
        for geometry in inspector.GetGeometries(ghost.GetBodyFrameIdOrThrow(body.index())):
            assert inspector.GetProximityProperties(geometry) is None  # never seen by contact or queries
            assert inspector.GetIllustrationProperties(geometry) is not None
    # The goal ghost is elsewhere than the arm at the start (it shows where the arm is sent).
    goal_ghost = aic.ghosts["goal"]
    X_goal = query.GetPoseInWorld(goal_ghost.GetBodyFrameIdOrThrow(goal_ghost.GetBodyByName(last_link).index()))
    X_arm = real.GetBodyByName(last_link).EvalPoseInWorld(real.GetMyContextFromRoot(context))
    assert np.linalg.norm(X_goal.translation() - X_arm.translation()) > 0.05


def test_no_viewer_no_drawing_systems():
    aic = build_diagram(load_scenario("panda"), loggers=False)
    names = [aic.diagram.GetSystems()[i].get_name() for i in range(len(aic.diagram.GetSystems()))]
    assert not [n for n in names if "ghost" in n or "meshcat" in n or "to_pose" in n]


@pytest.fixture(scope="module")
def panda_replay(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    html = folder / "panda.html"
    run, _ = simulate_watched(load_scenario("panda", ["run.duration=0.3"]), html=str(html))
    assert run.summary["torque_finite"]
    return html


def test_replay_is_one_standalone_file(panda_replay):
    text = panda_replay.read_text()
    assert text.lstrip().lower().startswith("<!doctype html") or text.lstrip().startswith("<html")
    assert "<script src=" not in text.replace(" ", "").replace("'", '"')  # no external script
    assert 'src="http' not in text and "src='http" not in text
    assert os.path.getsize(panda_replay) > 5e6  # the meshes are embedded (about 20 MiB)


def _require_chromium():
    if find_chromium() is None:
        reason = "no Chromium on PATH: scripts/setup installs the Debian package chromium where apt is usable"
        if os.environ.get("CI"):
            pytest.fail(reason + " (CI must run the browser test)")
        pytest.skip(reason)


def test_headless_chromium_draws_the_arm_from_the_replay(panda_replay, tmp_path):
    _require_chromium()
    empty_page = tmp_path / "empty.html"
    empty = local_meshcat()
    empty.SetProperty("/Axes", "visible", False)
    empty.SetCameraPose(**CAMERA)  # the Panda's camera
    empty_page.write_text(empty.StaticHtml())
    from PIL import Image

    shots = {}
    for name, page in (("arm", panda_replay), ("empty", empty_page)):
        png = screenshot(str(page), str(tmp_path / f"{name}.png"), width=640, height=480, wait_ms=2000)
        shots[name] = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    arm, blank = shots["arm"], shots["empty"]
    assert arm.shape == blank.shape == (480, 640, 3)
    region = (slice(120, 400), slice(200, 440))  # where the arm stands in that camera's view
    differs = np.abs(arm[region] - blank[region]).max(axis=2) > 40
    assert differs.mean() > 0.05, f"only {differs.mean():.1%} of the arm's region differs from an empty scene"
    corners = np.abs(arm[:40, :40] - blank[:40, :40]).max()
    assert corners < 40, "the background should be the same in both"


# ----------------------------------------------------------------------
# The belief and the goal are each visible, in their own colours, where they differ from the arm
def _hue_fractions(image):
    """Fractions of pixels in the belief's magenta and the goal's green (each channel in 0..255)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    magenta = (r - g > 60) & (b - g > 60)
    green = (g - r > 40) & (g - b > 40)
    return magenta.mean(), green.mean()


def test_the_belief_and_the_goal_show_in_their_colours_where_they_differ_from_the_arm(tmp_path):
    """The belief starts away from the arm (initial μ offset on joints 1, 2 and 4) and the goal
    is the pick-and-place's Center: in the last frame, drawn by headless Chromium, both
    ghosts' colours cover part of the arm's region of the picture. An empty scene (same
    camera) has neither colour, so the colour test does not fire on the background."""
    _require_chromium()
    from PIL import Image

    from drake_aic.viewer.scene import BELIEF_RGBA, GOAL_RGBA

    assert max(abs(a - b) for a, b in zip(BELIEF_RGBA[:3], GOAL_RGBA[:3])) > 0.5  # distinct hues
    home = np.array([0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483])
    offset = home + np.array([0.8, 0.5, 0.0, 0.4, 0.0, 0.0, 0.0])
    scenario = load_scenario("panda", ["run.duration=0.05", f"aic.initial_mu={offset.tolist()}"])
    run, _ = simulate_watched(scenario, screenshot=str(tmp_path / "ghosts.png"))
    belief_end = run.data["belief"][:7, -1]
    assert np.abs(belief_end - run.data["q"][:, -1]).max() > 0.3  # the belief is away from the arm
    assert np.abs(run.data["target"][:, -1] - run.data["q"][:, -1]).max() > 0.3  # and so is the goal
    empty = local_meshcat()
    empty.SetProperty("/Axes", "visible", False)
    empty.SetCameraPose(**CAMERA)
    (tmp_path / "empty.html").write_text(empty.StaticHtml())
    shots = {"ghosts": tmp_path / "ghosts.png", "empty": screenshot(str(tmp_path / "empty.html"), str(tmp_path / "empty.png"))}
    region = (slice(150, 600), slice(250, 800))  # the arm's region at 1024 × 768 (the legend is below it)
    fractions = {name: _hue_fractions(np.asarray(Image.open(png).convert("RGB"), dtype=float)[region])
                 for name, png in shots.items()}
    magenta, green = fractions["ghosts"]
    assert magenta > 0.01, f"only {magenta:.2%} of the arm's region is in the belief's colour"
    assert green > 0.01, f"only {green:.2%} of the arm's region is in the goal's colour"
    assert max(fractions["empty"]) < 0.001, fractions["empty"]


def test_a_replay_page_has_the_legend(panda_replay):
    from drake_aic.viewer.scene import LEGEND

    text = panda_replay.read_text()
    assert 'id="drake-aic-legend"' in text
    for name, _, words in LEGEND:
        assert f'data-ghost="{name}"' in text and words in text
