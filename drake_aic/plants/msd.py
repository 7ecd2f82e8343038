"""The paper's mass-spring-damper (§IV-C) as a one-joint MultibodyPlant.

ẍ = (a − k1 x − k2 ẋ)/m: a body of mass m on a prismatic joint along world x,
a :class:`PrismaticSpring` (k1, rest at x = 0), the joint's own damping (k2),
and one JointActuator for a. Gravity acts along −z, across the joint, so it
does no work. The plant is discrete with the control period as its step, so
plant and blocks update together.
"""

from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import PrismaticJoint, PrismaticSpring, SpatialInertia

from drake_aic.plants import PlantPorts


def add_mass_spring_damper(builder, *, mass=1.0, stiffness=1.0, damping=0.1, time_step=1e-3) -> PlantPorts:
    """Adds the plant (subsystem ``plant``) and returns its ports."""
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=time_step, use_sampled_output_ports=False), builder)
    plant.set_name("plant")
    body = plant.AddRigidBody("mass", SpatialInertia.SolidSphereWithMass(mass, 0.05))
    joint = plant.AddJoint(
        PrismaticJoint("x", plant.world_frame(), body.body_frame(), [1.0, 0.0, 0.0], damping=damping)
    )
    plant.AddForceElement(PrismaticSpring(joint, nominal_position=0.0, stiffness=stiffness))
    plant.AddJointActuator("a", joint)
    plant.Finalize()
    return PlantPorts(
        plant=plant,
        actuation=plant.get_actuation_input_port(),
        state=plant.get_state_output_port(),
        num_joints=1,
    )
