"""Control steps per second of the benchmark's environments, against the physics they contain.

For each robot and scenario: the dm_control environment and the Gymnasium wrapper step with
the action set's centre (resets excluded from the timing), and the raw cost of the MuJoCo
calls one control step contains (its substeps' `mj_step` plus the closing `mj_forward`),
timed in C with no Python in between. Target: an environment step costs at most 3x that.

    python benchmarks/env_speed.py [--steps 3000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import gymnasium
import mujoco
import numpy as np

import envs
from envs import gym_id


def _median_rate(run, steps: int, repeats: int) -> float:
    """Median over `repeats` of steps per second."""
    rates = []
    for _ in range(repeats):
        elapsed = run(steps)
        rates.append(steps / elapsed)
    return float(np.median(rates))


def dm_control_steps(robot: str, scenario: str):
    env = envs.load(robot, scenario, task_kwargs={"random": 0})
    action = envs.ROBOTS[robot].actions.centre
    env.reset()

    def run(steps: int) -> float:
        elapsed = 0.0
        for _ in range(steps):
            start = time.perf_counter()
            time_step = env.step(action)
            elapsed += time.perf_counter() - start
            if time_step.last():
                env.reset()
        return elapsed

    return env, run


def gymnasium_steps(robot: str, scenario: str):
    env = gymnasium.make(gym_id(envs.robot_spec(robot), scenario))
    action = envs.ROBOTS[robot].actions.centre
    env.reset(seed=0)

    def run(steps: int) -> float:
        elapsed = 0.0
        for _ in range(steps):
            start = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            elapsed += time.perf_counter() - start
            if terminated or truncated:
                env.reset()
        return elapsed

    return run


def raw_physics(env, steps: int) -> float:
    """Seconds for `steps` control steps' worth of mj_step substeps and one mj_forward each."""
    model, data = env.physics.model.ptr, env.physics.data.ptr
    substeps = round(env.task.robot.control_timestep / model.opt.timestep)
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, env.physics.data.ptr)
    data.ctrl[:] = env.task.robot.actions.centre
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(model, data, substeps)
        mujoco.mj_forward(model, data)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    header = (
        f"{'robot':<12} {'scenario':<9} {'dm_control/s':>13} {'gymnasium/s':>12} {'physics/s':>10} "
        f"{'dm ratio':>9} {'gym ratio':>10}"
    )
    print(header)
    print("-" * len(header))
    for robot in envs.ROBOTS:
        for scenario in ("empty", "dynamic"):
            env, dm_run = dm_control_steps(robot, scenario)
            dm_rate = _median_rate(dm_run, args.steps, args.repeats)
            gym_rate = _median_rate(gymnasium_steps(robot, scenario), args.steps, args.repeats)
            physics_rate = _median_rate(lambda n: raw_physics(env, n), args.steps, args.repeats)
            print(
                f"{robot:<12} {scenario:<9} {dm_rate:>13.0f} {gym_rate:>12.0f} {physics_rate:>10.0f} "
                f"{physics_rate / dm_rate:>8.2f}x {physics_rate / gym_rate:>9.2f}x"
            )
    print("rates are control steps per second (median of repeats); ratio = environment step time / physics time")


if __name__ == "__main__":
    main()
