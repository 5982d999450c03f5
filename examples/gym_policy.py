"""An evolved champion as the policy of the Gymnasium env ``hcce/TMaze-v0``.

    python examples/gym_policy.py [--champion wm-ss] [--strategy ss] [--trials 2]

The champion's genomes are decoded into a network once; each step feeds the 24 sensor
readings of the observation to the network (one synchronous step, plasticity on, as in
evolution) and sends the motor agent's wheel speeds, normalised to the robot's top speed, to
the env. Needs the ``gym`` extra.
"""

from __future__ import annotations

import argparse
import dataclasses

import gymnasium as gym
import jax
import numpy as np

from hcce.experiments import replay as rp
from hcce.neural import network
from hcce.neural.params import build_params
from hcce.world import register_envs


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--champion", default="wm-ss", help="shipped name or run dir")
    ap.add_argument("--strategy", default="ss", help="ss, os or any")
    ap.add_argument("--trials", type=int, default=2, help="trials of the episode (lifetime)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    champion = rp.load(args.champion)
    world = dataclasses.replace(champion.experiment.world, trials=args.trials)
    model = champion.experiment.model
    # One assembly: every genome as a batch of one.
    params = build_params(model, {n: np.asarray(g)[None] for n, g in champion.genomes.items()})

    @jax.jit
    def act(state, obs):
        state = network.step(params, state, obs[None])
        return state, network.motor_command(params, state)[0]

    register_envs()
    env = gym.make("hcce/TMaze-v0", config=world, strategy=args.strategy)
    obs, _ = env.reset(seed=args.seed)
    state = network.init_state(params)
    total, done, pairs, correct = 0.0, False, 0, 0
    while not done:
        state, speeds = act(state, obs)  # m/s
        # the env's actions are normalised: 1 is the robot's top wheel speed
        action = np.asarray(speeds) / world.robot.v_max
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        done = terminated or truncated
        if info["pair_end"]:
            pairs += 1
            correct += info["choice"] == info["correct_side"]
    env.close()
    print(f"{args.champion} under {args.strategy.upper()} rewards: {correct} of {pairs} pairs "
          f"in the correct arm, reward {total:.0f}")  # fmt: skip
    return {"pairs": pairs, "correct": correct, "reward": total}


if __name__ == "__main__":
    main()
