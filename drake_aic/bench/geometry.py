"""What the Panda's registered meshes cost a step, viewer or not."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import ConstantVectorSource

from drake_aic.bench.timing import H, Settings, interleaved, stats, timed


def measure_geometry(settings: Settings) -> dict:
    """What the Panda's registered meshes cost a step, viewer or not: plant + gravity
    compensation with zero torque and no viewer, with collision meshes, with visual meshes
    only (what a watched run has), and without a SceneGraph (every unwatched run): wall
    time of ``AdvanceTo`` per step, interleaved repeats."""
    from pydrake.systems.framework import DiagramBuilder

    from drake_aic.plants.panda import add_panda

    steps = int(round(settings.duration_s / H))

    def simulator(geometry: str):
        builder = DiagramBuilder()
        ports = add_panda(builder, time_step=H, geometry=geometry)
        zero = builder.AddSystem(ConstantVectorSource(np.zeros(7)))
        builder.Connect(zero.get_output_port(), ports.actuation)
        sim = Simulator(builder.Build())
        sim.Initialize()
        return sim

    sims = {name: simulator(name) for name in ("collision", "visual", "none")}
    trials = {k: (lambda s=s: timed(s.AdvanceTo, s.get_context().get_time() + steps * H)) for k, s in sims.items()}
    times = interleaved(trials, settings.repeats)
    out = {k: stats(np.asarray(v) / steps * 1e6) for k, v in times.items()}
    for name in ("collision", "visual"):
        out[f"{name}_over_none"] = stats(np.asarray(times[name]) / np.asarray(times["none"]))
    return out

