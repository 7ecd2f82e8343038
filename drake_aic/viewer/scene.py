"""Watch a run in Meshcat: the plant, the belief μ and the goal μ_d, live or as a replay.

:func:`add_visualization` adds to a diagram Drake's ``MeshcatVisualizer`` on the
plant's SceneGraph and two *ghosts*, visual-only copies of the plant drawn
translucent beside the real one:

* the **belief** (magenta, :data:`BELIEF_RGBA`): joint angles μ, the first n entries of
  the estimator's ``belief`` port, so a person sees the estimate and not only the motion;
* the **goal** (green, :data:`GOAL_RGBA`): the ``target`` μ_d.

The two hues are far from the plant's own colours (the Panda's white and black, the
block's red, the payload's orange) and from each other, and the belief is opaque enough
(α = 0.55) to read over the arm where the two overlap. In Meshcat's controls they are
the objects ``/drake/visualizer/belief`` and ``/drake/visualizer/goal`` (the plant is
``/drake/visualizer/<its model>``, e.g. ``panda``); a replay page also carries a legend
(:func:`legend_html`) in its lower left corner.

Each ghost is a finalized MultibodyPlant that is never simulated: it is registered
with the same SceneGraph as a geometry source, owned by the diagram through a
``SharedPointerSystem``, and posed by a ``MultibodyPositionToGeometryPose`` fed from
the port. Its geometries have only the illustration role, so neither contact nor any
query ever sees them, and a diagram built without a viewer has none of these systems
(no cost per step). A plant may draw more (``PlantPorts.draw_extras``): the
mass-spring-damper's spring, stretched between the wall and the block.

A standalone replay: :func:`record` starts Meshcat's recording before the run and
:func:`write_replay` writes ``Meshcat.StaticHtml()`` with the legend: one HTML file with
the viewer script inlined and the meshes embedded, which a browser opens with no network.
Its frames are ``ViewerConfig.replay_period`` apart (1/16 s; the browser interpolates
between them), which keeps the demo's 30 s replay under 10 MB.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.systems.primitives import MatrixGain, SharedPointerSystem
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

__all__ = ["BELIEF_RGBA", "GOAL_RGBA", "LEGEND", "ViewerConfig", "add_visualization", "legend_html", "record",
           "with_legend", "write_page", "write_replay"]

#: Colours of the ghosts (RGBA): the belief μ in magenta, the goal μ_d in green, both translucent.
BELIEF_RGBA = (0.75, 0.1, 0.85, 0.55)
GOAL_RGBA = (0.1, 0.8, 0.2, 0.35)
#: The replay's legend: (ghost, its colour or None for the plant as drawn, what it stands for).
LEGEND = (
    ("plant", None, "solid: the plant, its true state q"),
    ("belief", BELIEF_RGBA, "magenta ghost: the belief μ (the estimator's estimate of q)"),
    ("goal", GOAL_RGBA, "green ghost: the goal μ_d (the target)"),
)


@dataclass(frozen=True)
class ViewerConfig:
    """How a run is shown.

    Attributes:
        publish_period: seconds between frames drawn live.
        realtime_rate: pace of a live run (1 = real time, 0 = as fast as it goes).
        replay_period: seconds between the frames of a replay (the browser interpolates
            between them; the replay's size grows with its number of frames). A run that
            is only recorded is drawn at this period too.
    """

    publish_period: float = 1.0 / 32.0
    realtime_rate: float = 1.0
    replay_period: float = 1.0 / 16.0

    def __post_init__(self):
        for name in ("publish_period", "replay_period"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {value!r} is out of range; allowed: 0 < period < inf (s)")
        if not (np.isfinite(self.realtime_rate) and self.realtime_rate >= 0):
            raise ValueError(f"realtime_rate: {self.realtime_rate!r} is out of range; allowed: 0 <= rate < inf")


def add_visualization(builder, plant_ports, meshcat, *, config: ViewerConfig, goal=None, belief=None) -> dict:
    """Adds the MeshcatVisualizer, the goal and belief ghosts, and (msd) the spring.

    Args:
        builder: the DiagramBuilder holding the plant.
        plant_ports: the plant's PlantPorts (its ``scene_graph`` and ``make_ghost``).
        meshcat: the ``Meshcat`` to draw into (see :func:`drake_aic.network.local_meshcat`).
        config: publish period and pace.
        goal: output port of μ_d (n), or None for no goal ghost.
        belief: output port of the belief [μ; μ'; μ''] (3n; the u-AIC's [μ; μ'], 2n), or
            None for no belief ghost.

    Returns:
        The ghost plants by name (``goal``, ``belief``). The diagram owns them (a
        ``SharedPointerSystem`` named ``<name>_ghost`` each); use these references rather
        than ``SharedPointerSystem.get()``, which pydrake 1.51 answers only once.
    """
    ghosts = {}
    scene_graph, n = plant_ports.scene_graph, plant_ports.num_joints
    if scene_graph is None or plant_ports.make_ghost is None:
        raise ValueError("this plant has no geometry to draw (PlantPorts.scene_graph / make_ghost are unset)")
    if belief is not None:  # its joint angles μ: the first n of [μ; μ'; μ''] (or [μ; μ'])
        rest = np.zeros((n, belief.size() - n))
        angles = builder.AddNamedSystem("belief_angles", MatrixGain(np.hstack([np.eye(n), rest])))
        builder.Connect(belief, angles.get_input_port())
        belief = angles.get_output_port()
    for name, angles, rgba in (("goal", goal, GOAL_RGBA), ("belief", belief, BELIEF_RGBA)):
        if angles is None:
            continue
        ghost = ghosts[name] = plant_ports.make_ghost(scene_graph, name, rgba)
        builder.AddNamedSystem(f"{name}_ghost", SharedPointerSystem(ghost))
        to_pose = builder.AddNamedSystem(f"{name}_to_pose", MultibodyPositionToGeometryPose(ghost))
        builder.Connect(angles, to_pose.get_input_port())
        builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(ghost.get_source_id()))
    params = MeshcatVisualizerParams()
    params.role = Role.kIllustration
    params.publish_period = config.publish_period
    MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params).set_name("meshcat_visualizer")
    meshcat.SetProperty("/Axes", "visible", False)  # the world triad hides the plant's base
    if plant_ports.draw_extras is not None:
        plant_ports.draw_extras(builder, meshcat, config.publish_period)
    return ghosts


def record(meshcat, *, config: ViewerConfig, live: bool) -> None:
    """Starts recording a replay (a frame every ``config.replay_period``); ``live`` also
    draws every frame in open browsers."""
    meshcat.StartRecording(frames_per_second=1.0 / config.replay_period, set_visualizations_while_recording=live)


def _css(rgba) -> str:
    r, g, b = (round(255 * c) for c in rgba[:3])
    return f"rgb({r}, {g}, {b})"


def legend_html() -> str:
    """The legend of a replay page (lower left corner): a swatch of each ghost's colour
    and what it stands for, from :data:`LEGEND`."""
    box = "display:inline-block;width:14px;height:14px;margin-right:6px;vertical-align:-2px;border:1px solid #444;"
    items = "".join(
        f'<div data-ghost="{name}"><span style="{box}background:{_css(rgba) if rgba else "transparent"}"></span>'
        f"{text}</div>"
        for name, rgba, text in LEGEND
    )
    return ('<div id="drake-aic-legend" style="position:fixed;left:12px;bottom:12px;z-index:10;padding:8px 10px;'
            'background:rgba(255,255,255,0.85);border-radius:4px;font:14px sans-serif;color:#111;line-height:1.6">'
            f"{items}</div>")


def with_legend(html: str) -> str:
    """``html`` (a Meshcat ``StaticHtml()`` page) with :func:`legend_html` at the end of its body."""
    at = html.rfind("</body>")
    at = len(html) if at < 0 else at
    return html[:at] + legend_html() + "\n" + html[at:]


def write_page(meshcat, path: str) -> str:
    """Writes ``meshcat.StaticHtml()`` with the legend to ``path`` (atomically)."""
    from drake_aic.runs.outputs import write_atomic

    html = with_legend(meshcat.StaticHtml())
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(html)

    return write_atomic(path, write)


def write_replay(meshcat, path: str) -> str:
    """Publishes the recording and writes the standalone replay to ``path`` (atomically)."""
    meshcat.PublishRecording()
    return write_page(meshcat, path)
