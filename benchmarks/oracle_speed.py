"""What the oracle's rollouts cost: `envs.rollout.Rollouts` of N samples over the robot's planning
horizon from an episode of the dynamic scenario, per way of handling the obstacles ("tracked": moved
from the schedule at every substep and armed; "ignored": disarmed, contacts off where nothing else
can touch) and thread count, against as many bare `mj_step` calls on the episode's own model and
data in one C call (obstacles armed where the episode put them). Then the oracle itself at its
default settings (or --oracle-samples and --oracle-horizon): the median wall time of one control
step per episode (`OracleMPC.act` on --episodes episodes of the dynamic scenario, their first step,
which iterates 4 times, left out), per robot and rollout thread count.

    python benchmarks/oracle_speed.py [--samples 512] [--repeats 5] [--threads 0 2] [--robots car]
        [--oracle-samples 32 --oracle-horizon 3]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

import envs
from envs.rollout import OBSTACLES, Rollouts
from safediff.planning import PlannerConfig
from safediff.planning.mppi import OracleMPC


def _median_seconds(run, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bare_steps(env, steps: int) -> float:
    """Seconds for `steps` mj_step calls on a copy of the episode's data, in one C call."""
    model = env.physics.model.ptr
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, env.physics.data.ptr)
    data.ctrl[:] = env.task.robot.actions.centre
    start = time.perf_counter()
    mujoco.mj_step(model, data, steps)
    return time.perf_counter() - start


def oracle_step_seconds(robot: envs.RobotSpec, config: PlannerConfig, episodes: int, steps: int) -> float:
    """The median seconds of one oracle control step per episode, over `steps` warm-started steps."""
    environments = [envs.load(robot.name, "dynamic", task_kwargs={"random": 1000 + e}) for e in range(episodes)]
    observations = [environment.reset().observation for environment in environments]
    planner = OracleMPC(robot, config, list(range(episodes)))
    planner.bind(environments)
    times = []
    for step in range(steps + 1):
        start = time.perf_counter()
        actions = planner.act(observations)
        times.append((time.perf_counter() - start) / episodes)
        observations = [environment.step(action).observation for environment, action in zip(environments, actions)]
    return float(np.median(times[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--robots", nargs="+", default=["point_mass", "quadrotor2d"])
    parser.add_argument("--episodes", type=int, default=2, help="episodes planned together by the oracle")
    parser.add_argument("--steps", type=int, default=10, help="oracle control steps timed")
    oracle = PlannerConfig().oracle
    parser.add_argument("--oracle-samples", type=int, default=oracle.oracle_samples)
    parser.add_argument("--oracle-horizon", type=float, default=oracle.oracle_horizon, help="s")
    args = parser.parse_args()
    header = f"{'robot':<12} {'obstacles':<9} {'threads':>7} {'seconds':>8} {'us/step':>8}"
    print(header)
    print("-" * len(header))
    for name in args.robots:
        robot = envs.robot_spec(name)
        env = envs.load(name, "dynamic", task_kwargs={"random": 0})
        env.reset()
        actions = robot.actions.sample(np.random.RandomState(0), (args.samples, robot.horizon))
        snapshot = env.physics.snapshot()
        for obstacles in OBSTACLES:
            for threads in args.threads:
                rollouts = Rollouts(env.physics, threads=threads, obstacles=obstacles)
                seconds = _median_seconds(lambda: rollouts.run(snapshot, actions), args.repeats)
                steps = args.samples * robot.horizon * rollouts.substeps
                print(f"{name:<12} {obstacles:<9} {threads:>7} {seconds:>8.3f} {seconds / steps * 1e6:>8.2f}")
        steps = args.samples * robot.horizon * Rollouts(env.physics).substeps
        seconds = _median_seconds(lambda: bare_steps(env, steps), args.repeats)
        print(f"{name:<12} {'bare':<9} {'-':>7} {seconds:>8.3f} {seconds / steps * 1e6:>8.2f}")
    print("seconds: median wall time of one run of --samples rollouts over the robot's horizon; us/step per mj_step")
    print()
    header = f"{'robot':<12} {'threads':>7} {'s per step per episode':>23}"
    print(header)
    print("-" * len(header))
    for name in args.robots:
        for threads in sorted({max(threads, 1) for threads in args.threads}):  # --threads 0: the calling thread
            config = PlannerConfig(method="oracle").with_settings(
                rollout_threads=threads, oracle_samples=args.oracle_samples, oracle_horizon=args.oracle_horizon
            )
            seconds = oracle_step_seconds(envs.robot_spec(name), config, args.episodes, args.steps)
            print(f"{name:<12} {threads:>7} {seconds:>23.3f}")
    print(
        f"the oracle at {args.oracle_samples} samples over {args.oracle_horizon:g} s (the defaults: "
        f"{oracle.oracle_samples} over {oracle.oracle_horizon:g} s), --episodes episodes of the dynamic scenario"
    )


if __name__ == "__main__":
    main()
