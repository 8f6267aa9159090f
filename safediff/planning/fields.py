"""Each episode's cost-to-go field (`cost_to_go.DistanceField`), built from what the robot observes
and kept until its goal or its static obstacles change, and the waypoints read off it: the
cost-to-go ranking and guidance (`ranking`, `guidance`) and the aim (`PlannerConfig.aim`) read these."""

from __future__ import annotations

import numpy as np

from envs import RobotSpec
from safediff.planning.cost_to_go import INSIDE, DistanceField
from safediff.planning.regions import schedule_from_observation

WAYPOINT_INSIDE = 1000.0  # the waypoints' field: a way through an obstacle only where there is no other


class EpisodeFields:
    """The field of each of `episodes` episodes to its goal around the static obstacles it observes,
    each enlarged by `inflation` (m); moving obstacles are left to the safety stages.
    `goal_obstacles`, `inside_cost`: `DistanceField.around`'s."""

    def __init__(
        self,
        robot: RobotSpec,
        inflation: float,
        episodes: int,
        goal_obstacles: str = "dropped",
        inside_cost: float = INSIDE,
    ):
        self.robot, self.inflation = robot, inflation
        self.goal_obstacles, self.inside_cost = goal_obstacles, inside_cost
        self.position = list(robot.position_indices)  # where the robot's position sits in its state
        self.fields: list[tuple[bytes, DistanceField] | None] = [None] * episodes

    def field(self, episode: int, observation) -> DistanceField:
        """The episode's field, built again only when the goal or the static obstacles differ from those
        it was built for (read off the observation: nothing is built at a step that keeps them)."""
        still = (observation["obstacle_mask"] > 0) & np.all(observation["obstacle_velocity"] == 0, axis=-1)
        shapes = (observation[name][still] for name in ("obstacle_position", "obstacle_size", "obstacle_is_box"))
        key = b"".join(np.ascontiguousarray(a).tobytes() for a in (observation["goal"], *shapes))
        known = self.fields[episode]
        if known is None or known[0] != key:
            field = DistanceField.around(
                np.asarray(observation["goal"], dtype=np.float64),
                schedule_from_observation(observation, self.robot.arena),
                self.inflation,
                self.robot.arena,
                goal_obstacles=self.goal_obstacles,
                inside_cost=self.inside_cost,
            )
            self.fields[episode] = known = (key, field)
        return known[1]

    def forget(self, episodes: list[int] | None = None) -> None:
        for e in range(len(self.fields)) if episodes is None else episodes:
            self.fields[e] = None


class Waypoints(EpisodeFields):
    """Where the models aim with `PlannerConfig.aim` "waypoint" (`feasible`'s default): the waypoint in
    sight on each episode's way to its goal. The value model learned the distance to a goal with no
    obstacle between, and the distilled model the plans its guidance makes: aimed at a goal behind a
    wall, every plan runs into the wall and stops there; aimed at the corner the way turns round, they
    run to the gap. Where the goal is in sight it is the goal itself, so the planner is unchanged
    there. A way through an obstacle costs `WAYPOINT_INSIDE` times its length: a wall is gone
    round, however long the way."""

    def __init__(self, robot: RobotSpec, inflation: float, episodes: int, goal_obstacles: str = "dropped"):
        super().__init__(robot, inflation, episodes, goal_obstacles, WAYPOINT_INSIDE)

    def __call__(self, episodes: list[int], observations: list) -> np.ndarray:
        """(E, 2) m: each episode's waypoint from the robot's position in its observation."""
        return np.stack(
            [self.field(e, o).waypoint(np.asarray(o["state"])[self.position]) for e, o in zip(episodes, observations)]
        )
