"""Ask/tell optimisers over the unit box [0, 1]^D: the robust tune's search (handeye_core/robust.py).

The robust tune's objective changes while it searches (its active set of poses grows), so it needs
an optimiser it can drive one generation at a time and whose remembered costs it can refresh:

- :class:`DifferentialEvolution`: DE/rand/1/bin as scipy's ``differential_evolution`` runs it for
  the nominal tune (mutation dithered in [0.5, 1) per generation, recombination 0.9, a Sobol
  initial population of popsize x D with the start points in it, deferred updating), written out
  so the population's costs can be re-evaluated when the objective changes (:meth:`refresh`).
- :class:`CMAES`: the ``cma`` package's CMA-ES (its default population 4 + 3 ln D), started at the
  best start point with step 0.25 of the box. Optional: ``cma`` is imported only when chosen.

Both are deterministic given ``seed``. The robust tune measured both on the same task, budget and
seeds (docs/robust-tuning.md) and uses the better one by default.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

OPTIMISERS: tuple[str, ...] = ("de", "cmaes")


class DifferentialEvolution:
    """DE/rand/1/bin in [0, 1]^D; ``ask`` a generation, ``tell`` its costs."""

    name = "de"

    def __init__(self, starts: Sequence[np.ndarray], popsize: int = 4, seed: int = 0,
                 mutation: tuple[float, float] = (0.5, 1.0), recombination: float = 0.9):
        d = len(starts[0])
        self.rng = np.random.default_rng(seed)
        self.n = max(5, popsize * d)
        self.mutation, self.cr = mutation, recombination
        from scipy.stats import qmc  # scipy.stats costs 0.3 s to import: only when searching

        sample = qmc.Sobol(d, seed=seed).random(2 ** math.ceil(math.log2(self.n)))[: self.n] \
            if d > 1 else qmc.LatinHypercube(d, seed=seed).random(self.n)
        for j, s in enumerate(starts[: self.n]):
            sample[j] = np.clip(s, 0.0, 1.0)
        self.pop = sample
        self.costs: np.ndarray | None = None  # of self.pop, once told
        self._trials: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        """The next generation (N, D): the initial population first, then trial vectors."""
        if self.costs is None:
            return self.pop.copy()
        f = self.rng.uniform(*self.mutation)
        trials = np.empty_like(self.pop)
        d = self.pop.shape[1]
        for i in range(self.n):
            a, b, c = self.rng.choice([k for k in range(self.n) if k != i], 3, replace=False)
            mutant = np.clip(self.pop[a] + f * (self.pop[b] - self.pop[c]), 0.0, 1.0)
            cross = self.rng.random(d) < self.cr
            cross[self.rng.integers(d)] = True
            trials[i] = np.where(cross, mutant, self.pop[i])
        self._trials = trials
        return trials.copy()

    def tell(self, xs: np.ndarray, costs: np.ndarray) -> None:
        if self.costs is None:
            self.pop, self.costs = np.array(xs), np.array(costs, dtype=float)
            return
        better = costs <= self.costs
        self.pop[better], self.costs[better] = xs[better], costs[better]

    def population(self) -> np.ndarray:
        """What :meth:`refresh` needs the costs of (empty before the first tell)."""
        return self.pop.copy() if self.costs is not None else np.empty((0, self.pop.shape[1]))

    def refresh(self, costs: np.ndarray) -> None:
        """The population's costs under a changed objective (same order as population())."""
        if self.costs is not None:
            self.costs = np.array(costs, dtype=float)


class CMAES:
    """CMA-ES (package ``cma``) in [0, 1]^D, started at the first start point."""

    name = "cmaes"

    def __init__(self, starts: Sequence[np.ndarray], popsize: int | None = None, seed: int = 0,
                 sigma0: float = 0.25):
        import cma  # optional dependency: only when this optimiser is chosen

        opts = {"bounds": [0.0, 1.0], "seed": int(seed) + 1,  # cma's seed 0 means "random"
                "verbose": -9, "tolx": 0, "tolfun": 0, "tolflatfitness": 10**9,
                "tolfunhist": 0, "tolstagnation": 10**9, "maxiter": 10**9}
        if popsize is not None:
            opts["popsize"] = int(popsize)
        x0 = np.clip(starts[0], 0.0, 1.0)
        self.d = len(x0)
        if self.d == 1:  # cma needs 2 dimensions: a second one that changes nothing
            x0 = np.array([x0[0], 0.5])
        self.es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
        self.n = int(self.es.popsize)
        self._asked: list = []

    def ask(self) -> np.ndarray:
        self._asked = self.es.ask()
        return np.clip(np.array(self._asked), 0.0, 1.0)[:, : self.d]

    def tell(self, xs: np.ndarray, costs: np.ndarray) -> None:
        self.es.tell(self._asked, [float(c) for c in costs])

    def population(self) -> np.ndarray:
        return np.empty((0, self.d))  # every generation is evaluated afresh: nothing to refresh

    def refresh(self, costs: np.ndarray) -> None:
        pass


def make_optimiser(name: str, starts: Sequence[np.ndarray], popsize: int, seed: int):
    """The optimiser called ``name`` (one of OPTIMISERS); ``popsize`` is DE's per dimension."""
    if name == "de":
        return DifferentialEvolution(starts, popsize, seed)
    if name == "cmaes":
        return CMAES(starts, None, seed)
    raise ValueError(f"unknown optimiser {name!r} (one of {', '.join(OPTIMISERS)})")


__all__ = ["CMAES", "DifferentialEvolution", "OPTIMISERS", "make_optimiser"]
