"""Task and physics constants: the one place they are defined.

The values follow the multi-agent particle environment (MPE) that the SPSP paper and its TRANSFER
baseline build on. Training, evaluation, the pymunk world, the ROS nodes and the tests all read
them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

# --- physics (MPE double integrator) ---------------------------------------------------------
DT = 0.1  # s per environment step
DAMPING = 0.25  # v <- (1 - DAMPING) v each step
MASS = 1.0  # kg, every agent
CONTACT_FORCE = 100.0  # N, stiffness of the soft contact
CONTACT_MARGIN = 1e-3  # m, softness of the soft contact
ARENA_HALF_SIDE = 1.0  # m, the arena is the closed square [-1, 1]^2

# --- perception ------------------------------------------------------------------------------
OBSERVATION_RADIUS = 1.5  # D_O, m
INTERACTION_RADIUS = 2.0  # D_I, m
# K of the topological neighbourhoods: a robot perceives the K nearest entities of each group
# and interacts with its K nearest robots (itself included in both). 0 means every one in range:
# the paper's, and every policy file that records no K.
NEIGHBOURS_ALL = 0

# --- episodes --------------------------------------------------------------------------------
MAX_EPISODE_STEPS = 50

# --- roles -----------------------------------------------------------------------------------
ROLE_SHEEP = 0  # same values as spsp_msgs/RobotState.ROLE_*
ROLE_WOLF = 1
KIND_FOOD = 0  # same values as spsp_msgs/StaticEntity.KIND_*
KIND_OBSTACLE = 1


@dataclass(frozen=True)
class Body:
    """How one kind of disc moves: radius (m), acceleration per unit action (m/s^2), speed cap."""

    radius: float
    accel: float
    max_speed: float | None  # m/s; None: bounded only by damping (MPE's default)


FOOD_SHEEP = Body(radius=0.05, accel=5.0, max_speed=None)
WOLF = Body(radius=0.075, accel=3.0, max_speed=1.0)
PREY_SHEEP = Body(radius=0.05, accel=4.0, max_speed=1.3)

FOOD_RADIUS = 0.05  # m, food does not collide
OBSTACLE_RADIUS = 0.2  # m
OBSTACLE_PLACEMENT_HALF_SIDE = 0.9  # obstacles are placed inside [-0.9, 0.9]^2 without overlap

# --- rewards and success ---------------------------------------------------------------------
FOOD_SUCCESS_DISTANCE = 0.1  # m, every matched sheep-food distance below this is a success
COLLISION_PENALTY = 1.0  # per colliding partner (sheep-sheep; wolf-wolf, wolf-obstacle)
CATCH_REWARD = 10.0  # to every wolf, per sheep caught

# --- actions ---------------------------------------------------------------------------------
# Discrete unit forces, scaled by the role's acceleration. The paper uses the first four; the
# optional fifth is a no-op.
ACTION_DIRECTIONS = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (0.0, 0.0))
NUM_ACTIONS = 4
NUM_ACTIONS_WITH_NOOP = 5
# a command slot without a command (none sent yet this episode, or none arrived): no force
NO_COMMAND = -1

# --- observation layout (the networks' input shapes come from here) ------------------------
SELF_FEATURES = 5  # own [x, y, vx, vy, alive], arena frame
ENTITY_FEATURES = 5  # [dx, dy, dvx, dvy, alive] relative to the observing agent
GROUPS = ("homogeneous", "heterogeneous", "non_agent")  # phi1, phi2, phi3
