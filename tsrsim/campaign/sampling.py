"""The samples of a campaign: full-factorial grid points times random draws.

Sample ``i`` (0 <= i < n_grid * samples) takes grid point ``i % n_grid`` (the grids in file
order, the last one varying fastest: the points in turn, so that sample ``i``'s point does not
depend on the number of samples) and draw ``i`` of the other dispersions. Every draw is the
inverse CDF of a uniform number ``u`` in (0, 1):

* ``random``: ``u`` from the generator of sample ``i``, ``SeedSequence(seed, spawn_key=(0, i))``,
  one number per dispersion in file order; sample ``i``'s values do not depend on the number
  of samples (a campaign extended with ``--samples`` keeps its first rows);
* ``lhs``: a Latin hypercube over all ``n`` draws: per dispersion, ``u = (pi + v) / n`` with
  ``pi`` a random permutation of ``0..n-1`` and ``v`` uniform, from
  ``SeedSequence(seed, spawn_key=(2,))`` (each stratum ``[k/n, (k+1)/n)`` holds one draw).

The scenario seed of sample ``i`` is the first 32-bit word of
``SeedSequence(seed, spawn_key=(1, i))``: independent of the draws and of every other sample.
"""
from __future__ import annotations

import itertools

import numpy as np
from scipy import special, stats

from tsrsim.campaign.spec import Campaign, Choice, LogNormal, Normal, TruncatedNormal, Uniform


def ppf(d, u: np.ndarray) -> np.ndarray | list:
    """The inverse CDF of dispersion ``d`` at ``u`` (values of a choice as a list)."""
    u = np.asarray(u, dtype=float)
    if isinstance(d, Uniform):
        return d.low + u * (d.high - d.low)
    if isinstance(d, Normal):
        return d.mean + d.std * special.ndtri(u)
    if isinstance(d, TruncatedNormal):
        a, b = (d.low - d.mean) / d.std, (d.high - d.mean) / d.std
        return stats.truncnorm.ppf(u, a, b, loc=d.mean, scale=d.std)
    if isinstance(d, LogNormal):
        return np.exp(d.mu + d.sigma * special.ndtri(u))
    if isinstance(d, Choice):
        w = np.ones(len(d.values)) if d.weights is None else np.asarray(d.weights, dtype=float)
        edges = np.cumsum(w) / w.sum()
        idx = np.minimum(np.searchsorted(edges, u, side="right"), len(d.values) - 1)
        return [d.values[int(j)] for j in np.atleast_1d(idx)]
    raise TypeError(f"no inverse CDF for {d!r}")


def sample_seed(seed: int, i: int) -> int:
    """The scenario seed of sample ``i``."""
    return int(np.random.SeedSequence(seed, spawn_key=(1, i)).generate_state(1, np.uint32)[0])


def latin_hypercube(n: int, dims: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, dims)`` uniforms, one in each of the ``n`` strata of every dimension."""
    u = np.empty((n, dims))
    for j in range(dims):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def uniforms(camp: Campaign, indices) -> np.ndarray:
    """The uniforms of the random dispersions for the samples ``indices``: (len, dims)."""
    keys = camp.random_keys
    indices = list(indices)
    if camp.sampling == "lhs":
        rng = np.random.default_rng(np.random.SeedSequence(camp.seed, spawn_key=(2,)))
        return latin_hypercube(camp.n_total, len(keys), rng)[indices]
    out = np.empty((len(indices), len(keys)))
    for r, i in enumerate(indices):
        out[r] = np.random.default_rng(np.random.SeedSequence(camp.seed, spawn_key=(0, i))).random(len(keys))
    return out


def plain(v):
    """numpy scalars -> Python (YAML, Parquet and the scenario loader take them as such)."""
    return v.item() if isinstance(v, np.generic) else v


def samples(camp: Campaign, indices=None) -> list[dict]:
    """For each sample: ``{"sample": i, "seed": s, "scenario": base, "values": {key: value}}``
    (``values`` in file order, absolute values for relative dispersions; ``scenario`` the base
    file of the sample, which a ``scenario`` dispersion chooses)."""
    indices = range(camp.n_total) if indices is None else list(indices)
    grid_keys, rand_keys = camp.grid_keys, camp.random_keys
    grid = list(itertools.product(*(camp.dispersions[k].values for k in grid_keys)))
    u = uniforms(camp, indices)
    out = []
    for r, i in enumerate(indices):
        picked = dict(zip(grid_keys, grid[i % len(grid)]))
        for j, key in enumerate(rand_keys):
            v = ppf(camp.dispersions[key], u[r, j:j + 1])
            picked[key] = plain(v[0] if isinstance(v, list) else v[0])
        base = picked.get("scenario", camp.base)
        values = {}
        for key in camp.dispersions:  # file order
            v = picked[key]
            if getattr(camp.dispersions[key], "relative", False):
                v = float(v) * camp.base_values[(base, key)]
            values[key] = plain(v)
        out.append({"sample": i, "seed": sample_seed(camp.seed, i), "scenario": base, "values": values})
    return out
