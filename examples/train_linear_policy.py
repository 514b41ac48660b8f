"""Train a small linear feedback policy (examples/linear_policy.py: nine gains) with the cross-entropy method
on scenario 1 at 1 kHz with its sensors (a star tracker, a gyro and the MEKF per spacecraft), then compare it
with PPC and PD consensus on the same scenario:

    python examples/train_linear_policy.py
    ppc-mj compare scenarios/navigation/scenario1_1khz_mekf.yaml \
        --controllers ppc,examples/pd_consensus.py:PDConsensus,examples/linear_policy.py:LearnedLinear

The policy observes what the navigation gives a controller (the MEKF's attitude and the bias-corrected gyro
rate) and is rewarded on the truth. Each generation evaluates its whole population at once, one candidate per
copy of a ``VectorFormationEnv`` over the scenario's full 60 s (all copies from the same initial state, of
seed 2, 3 or 4 by generation, each copy's sensors drawn from its own seed; seed 1, the scenario's own and the
one ``compare`` runs, is held out; shorter episodes miss the later part of the leader's cone, where gains
trained on 20 s left the envelope). A candidate is judged on one whole episode: the copies do not reset
(``autoreset_mode="Disabled"``), one that leaves the envelope waits, charged the exit cost. CEM starts from
the mean kp = 1, kd = 2, kw = 0.5 on every axis, standard deviation 1, and keeps the best quarter. The policy
acts every 10 ms of the 1 kHz scenario (``decision_period``: sensors, network and referee run every 1 ms, the
torque is held in between, as ``LearnedLinear`` holds it in a run); the fitness is the environment's reward
summed over the agents and the episode (``ppc_mj.envs.Reward``: the referee's xi on the true state, the
torque, the exit cost). The gains are saved to examples/linear_policy.npz, which LearnedLinear loads.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from linear_policy import SAVED, features

from ppc_mj.envs import VectorFormationEnv

SCENARIO = Path(__file__).parents[1] / "scenarios" / "navigation" / "scenario1_1khz_mekf.yaml"
DECISION_PERIOD = 0.01  # [s]
TRAIN_SEEDS = (2, 3, 4)  # the scenario's own seed, 1, is what `ppc-mj compare` runs: held out


def rollout(env: VectorFormationEnv, gains: np.ndarray, seed: int) -> np.ndarray:
    """Each copy's return with its own gains (B, 3, 3), every copy from the state scenario ``seed`` draws
    (copy c's sensors from seed + c)."""
    b, n = env.copies, env.n
    one = VectorFormationEnv(env.scenario, 1)
    one.reset(seed=seed)
    x, w = one.engine.episode.x_init, one.engine.episode.omega_init
    obs, _ = env.reset(seed=seed, state=(np.tile(x, (b, 1, 1)), np.tile(w, (b, 1, 1))))
    total = np.zeros(b)
    kp, kd, kw = (gains[:, k][:, None, :] for k in range(3))  # (B, 1, 3)
    while not env.done:
        e, e_dot, omega = (a.reshape(b, n, 3) for a in features(obs.reshape(b * n, -1)))
        obs, reward, *_ = env.step(-(kp * e + kd * e_dot + kw * omega))
        total += reward.sum(axis=1)
    return total


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--generations", type=int, default=8)
    p.add_argument("--population", type=int, default=16)
    p.add_argument("--duration", type=float, default=60.0, help="training episode length [s]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=SAVED)
    p.add_argument("--scenario", type=Path, default=SCENARIO, help="to train on (default: with sensors and MEKF)")
    args = p.parse_args()
    env = VectorFormationEnv(args.scenario, args.population, overrides=[f"duration={args.duration}"],
                             decision_period=DECISION_PERIOD, autoreset_mode="Disabled")
    rng = np.random.default_rng(args.seed)
    mean, std = np.array([[1.0] * 3, [2.0] * 3, [0.5] * 3]), np.ones((3, 3))
    elite = max(2, args.population // 4)
    start, history = time.perf_counter(), []
    for g in range(args.generations):
        gains = mean + std * rng.normal(size=(args.population, 3, 3))
        fitness = rollout(env, gains, seed=TRAIN_SEEDS[g % len(TRAIN_SEEDS)])
        best = gains[np.argsort(fitness)[::-1][:elite]]
        mean, std = best.mean(axis=0), np.maximum(0.7 * best.std(axis=0) + 0.3 * std, 0.02)
        history.append(float(fitness.max()))
        print(f"generation {g:2d}: best return {fitness.max():9.3f}, mean {fitness.mean():9.3f}, "
              f"kp {np.round(mean[0], 2)} kd {np.round(mean[1], 2)} kw {np.round(mean[2], 2)} "
              f"({time.perf_counter() - start:.0f} s)", flush=True)
    final = rollout(VectorFormationEnv(env.scenario, 1, autoreset_mode="Disabled"), mean[None], seed=1)[0]
    np.savez(args.out, gains=mean, torque_bound=env.torque_bound, decision_period=DECISION_PERIOD,
             best_return=np.array(history), final_return=final)
    print(f"gains (rows kp, kd, kw; columns x, y, z):\n{np.round(mean, 3)}\nreturn of the mean on seed 1 (held out): "
          f"{final:.3f}; saved to {args.out} ({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
