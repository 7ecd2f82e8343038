"""Plants the active inference blocks can drive.

Each plant factory adds its systems to a ``DiagramBuilder`` and returns a
:class:`PlantPorts`, so the diagram builder can wire any plant with ``n``
actuated joints the same way.
"""

from dataclasses import dataclass, field

from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import InputPort, OutputPort


@dataclass
class PlantPorts:
    """What the diagram builder needs from a plant.

    Attributes:
        plant: the MultibodyPlant (subsystem name ``plant``).
        actuation: input port that takes the controller's torque (n).
        state: output port of the true plant state [q; v] (2n).
        num_joints: n, the number of controlled joints.
        reports: extra output ports worth logging (e.g. torque-limit counts),
            by name.
    """

    plant: MultibodyPlant
    actuation: InputPort
    state: OutputPort
    num_joints: int
    reports: dict[str, OutputPort] = field(default_factory=dict)
