"""Success statistics: intervals and spreads over episodes and training seeds (fractions in [0, 1])."""
from __future__ import annotations

import math

import numpy as np


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (fractions); (0, 1) when n == 0."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes={successes}, n={n}; expected 0 <= successes <= n")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def sample_std(values: list[float]) -> float | None:
    """Sample standard deviation (n - 1); None for fewer than two values."""
    if len(values) < 2:
        return None
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


# ---------------------------------------------------------------- over training seeds, then episodes

BOOTSTRAP_SAMPLES = 10_000  # enough for a 95 % interval to move by well under a point between seeds of the generator
SeedCounts = list  # [(successes, episodes) per training seed] of one (variant, task) cell


def bootstrap_means(seed_counts: SeedCounts, rng: np.random.Generator, samples: int = BOOTSTRAP_SAMPLES) -> np.ndarray:
    """The experiment's own resampling, level by level: draw the training seeds with replacement, then each drawn
    seed's episodes with replacement (a binomial draw at that seed's rate, the outcomes being 0/1); returns
    `samples` means of the drawn seeds' success rates."""
    counts = np.asarray(seed_counts, dtype=np.int64).reshape(-1, 2)
    if len(counts) == 0 or (counts[:, 1] <= 0).any():
        raise ValueError(f"bootstrap_means: expected (successes, episodes > 0) per seed, got {seed_counts}")
    drawn = counts[rng.integers(0, len(counts), size=(samples, len(counts)))]  # (samples, seeds, 2)
    episodes = drawn[..., 1]
    return (rng.binomial(episodes, drawn[..., 0] / episodes) / episodes).mean(axis=1)


def seed_interval(cells: list[SeedCounts], level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Hierarchical bootstrap interval of the mean success over training seeds (several cells: of the mean of
    their means, each resampled on its own), at `level`; the same numbers on every run (a fixed generator)."""
    rng = np.random.default_rng(seed)
    means = np.mean([bootstrap_means(c, rng) for c in cells], axis=0)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def same_seed_counts(cells: list[SeedCounts]) -> bool:
    """Whether every cell has as many seeds: an average over tasks, seed by seed, needs it."""
    return len({len(cell) for cell in cells}) <= 1


def seed_difference(a: list[SeedCounts], b: list[SeedCounts], level: float = 0.95, seed: int = 0) -> dict:
    """Is a's success different from b's, with training seeds as the units? a and b: one SeedCounts per task (one
    task: a cell; several: their average, the mean of task means). Returns the difference of the means, its
    hierarchical bootstrap interval at `level`, and Welch's t-test (two-sided p) on the per-seed rates, averaged over
    the tasks seed by seed; the p is NaN when neither side varies over its seeds, None with fewer than two seeds."""
    from scipy.stats import ttest_ind  # scipy comes with robosuite; only this test needs it
    for side in (a, b):
        if not same_seed_counts(side):
            raise ValueError(f"seed_difference: an average over tasks needs as many seeds in every task, got "
                             f"{[len(cell) for cell in side]} seeds")
    rng = np.random.default_rng(seed)
    diffs = (np.mean([bootstrap_means(c, rng) for c in a], axis=0)
             - np.mean([bootstrap_means(c, rng) for c in b], axis=0))
    lo, hi = np.quantile(diffs, [(1 - level) / 2, (1 + level) / 2])
    rates_a, rates_b = (np.mean([[s / n for s, n in cell] for cell in side], axis=0) for side in (a, b))
    welch = float(ttest_ind(rates_a, rates_b, equal_var=False).pvalue) if min(len(rates_a), len(rates_b)) > 1 else None
    return {"difference": float(rates_a.mean() - rates_b.mean()), "interval": (float(lo), float(hi)), "welch_p": welch}
