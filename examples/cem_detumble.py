"""Cross-entropy search of a linear rate feedback for the detumble, on the Gymnasium API.

    python examples/cem_detumble.py [--iterations 6] [--population 8] [--duration 5]

The policy is a linear rate feedback (N m; qd the 7 measured rates, rad/s, base first): the
base torque u_0 = -h . qd (h: 7 gains, N m s/rad, signed) and each joint torque u_j = -g_j qd_j
(g: 6 damping gains, searched in log10), 13 parameters found by the cross-entropy method
(sample a population from a Gaussian, keep the best quarter, refit). Each candidate is scored by the return of one
episode of ``tsrsim/Detumble-v0`` (reward: docs/model/envs.md). Prints the zero-action
return, the best return found and its gains; trains nothing heavy (a minute or so on 2 cores
with the defaults).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def gains_of(theta: np.ndarray) -> np.ndarray:
    """The (7, 7) feedback matrix K (u = -K qd) of the 13 parameters."""
    K = np.zeros((7, 7))
    K[0] = 100.0 * theta[:7]
    K[np.arange(1, 7), np.arange(1, 7)] = 10.0 ** theta[7:]
    return K


def episode_return(env, K: np.ndarray, seed: int = 0) -> float:
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    lo, hi = env.action_space.low, env.action_space.high
    while not done:
        u = np.clip(-K @ obs["qd"], lo, hi)
        obs, r, terminated, truncated, _ = env.step(u)
        total += r
        done = terminated or truncated
    return total


def search(iterations: int = 6, population: int = 8, duration: float = 5.0, seed: int = 0):
    """(zero-action return, best return, best gains)."""
    import gymnasium

    import tsrsim.envs  # noqa: F401  (registers tsrsim/Detumble-v0)

    env = gymnasium.make("tsrsim/Detumble-v0", duration=duration).unwrapped
    rng = np.random.default_rng(seed)
    zero = episode_return(env, np.zeros((7, 7)))
    mean = np.concatenate([np.zeros(7), np.ones(6)])  # h / 100; log10 g (10 N m s/rad)
    std = np.ones(13)
    best, best_gains = -np.inf, np.zeros((7, 7))
    n_elite = max(2, population // 4)
    for it in range(iterations):
        thetas = mean + std * rng.standard_normal((population, 13))
        returns = np.array([episode_return(env, gains_of(th)) for th in thetas])
        order = np.argsort(returns)[::-1]
        if returns[order[0]] > best:
            best, best_gains = float(returns[order[0]]), gains_of(thetas[order[0]])
        elite = thetas[order[:n_elite]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.05
        print(f"iteration {it + 1}: best {returns[order[0]]:.4f}, elite mean {returns[order[:n_elite]].mean():.4f}")
    env.close()
    return zero, best, best_gains


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--population", type=int, default=8)
    ap.add_argument("--duration", type=float, default=5.0, help="episode length, s")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    zero, best, gains = search(a.iterations, a.population, a.duration, a.seed)
    print(f"zero action: return {zero:.4f}")
    print(f"linear rate feedback: return {best:.4f}; base row h (N m s/rad) {np.array2string(gains[0], precision=1)}, "
          f"joint damping g {np.array2string(np.diag(gains)[1:], precision=2)}")
    return 0 if best > zero else 1


if __name__ == "__main__":
    sys.exit(main())
