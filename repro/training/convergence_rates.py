"""How often the convergence rule's trend test fires, on simulated curves: `python -m repro.training.convergence_rates`.

Each scenario draws `DRAWS` windows of `WINDOW` validations (the cpu profile's window: the last 35 % of 250
epochs validated every 5) of the reported accuracy at `SCATTER` of scatter between validations (10 % data), and
counts the share the trend test calls a rise (`repro.training.convergence.trend`'s test: the HAC t at least its
critical value and a rise of at least `ConvergenceRule.min_rise`). A flat curve's share is the false-alarm
rate, a rising one's the detection rate. Scatter is independent or AR(1) (successive validations of one run are
correlated: the weights change little between them), at the same marginal size. Version 4's test (ordinary
least squares, t >= 2) is read on the same curves beside it. The last line runs the whole rule (`diagnose`)
on flat runs of 250 epochs whose loss and accuracy scatter independently: the share it calls still learning,
which adds the best checkpoint falling on the last validation by chance. docs/training.md "Convergence" prints this table.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from repro.training import convergence as C

DRAWS, WINDOW, EVERY, SCATTER, SEED = 2000, 18, 5, 0.07, 20261223
# name, rise over the window (accuracy units), AR(1) coefficient, collapse (two validations 30 points down)
SCENARIOS = (
    ("flat, independent scatter", 0.0, 0.0, False),
    ("flat, AR(1) 0.5", 0.0, 0.5, False),
    ("flat, AR(1) 0.8", 0.0, 0.8, False),
    ("flat, a collapse in the first two validations", 0.0, 0.0, True),
    ("+13 points, independent scatter", 0.13, 0.0, False),
    ("+20 points, independent scatter", 0.20, 0.0, False),
    ("+13 points, AR(1) 0.5", 0.13, 0.5, False),
    ("+20 points, AR(1) 0.5", 0.20, 0.5, False),
)


def ar1(rng: np.random.Generator, draws: int, n: int, rho: float) -> np.ndarray:
    """``[draws, n]`` AR(1) noise of unit marginal variance."""
    e = rng.standard_normal((draws, n))
    out = np.empty_like(e)
    out[:, 0] = e[:, 0]
    for i in range(1, n):
        out[:, i] = rho * out[:, i - 1] + math.sqrt(1 - rho**2) * e[:, i]
    return out


def _ols_t(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Version 4's t: the slope over its ordinary least-squares standard error, per row of ``y``."""
    xc = x - x.mean()
    slope = (y - y.mean(axis=1, keepdims=True)) @ xc / (xc @ xc)
    resid = y - y.mean(axis=1, keepdims=True) - slope[:, None] * xc
    se = np.sqrt((resid**2).sum(axis=1) / (len(x) - 2) / (xc @ xc))
    return slope / se


def window_rates(
    rise: float, rho: float, collapse: bool, rule: C.ConvergenceRule | None = None, seed: int = SEED
) -> tuple[float, float]:
    """(version 5's, version 4's) share of simulated windows called a rise."""
    rule = rule or C.ConvergenceRule()
    rng = np.random.default_rng(seed)
    x = np.arange(WINDOW, dtype=float) * EVERY
    width = WINDOW * EVERY
    y = 0.8 + rise * x / width + SCATTER * ar1(rng, DRAWS, WINDOW, rho)
    if collapse:
        y[:, :2] -= 0.30
    lags = C.hac_lags(WINDOW, rule)
    slope, t = C.hac_t(x, y, lags)
    change = slope * width
    crit = C.critical_t(tuple(x), lags, rule.trend_alpha)
    v5 = np.mean((t >= crit) & (change >= rule.min_rise))
    v4 = np.mean((_ols_t(x, y) >= 2.0) & (change >= 0.02))
    return float(v5), float(v4)


def flat_run_rate(draws: int = 500, epochs: int = 250, seed: int = SEED) -> float:
    """The share of flat runs (accuracy 0.8 and loss 1.0, independent scatter, validated every 5 epochs) that
    `diagnose` calls still learning."""
    rng = np.random.default_rng(seed)
    e = np.arange(1, epochs + 1)
    validated = (e % EVERY == 0) | (e == epochs)
    bad = 0
    for _ in range(draws):
        acc = np.where(validated, 0.8 + SCATTER * rng.standard_normal(epochs), np.nan)
        loss = np.where(validated, 1.0 + 0.02 * rng.standard_normal(epochs), np.nan)
        h = pd.DataFrame({"val/loss": loss, "val/true_final_accuracy": acc}, index=pd.Index(e, name="epoch"))
        bad += C.diagnose(h, None, per_step=True).status == C.STILL_LEARNING
    return bad / draws


def table() -> list[tuple[str, float, float]]:
    """(scenario, version 5's rate, version 4's rate) for every scenario."""
    return [(name, *window_rates(rise, rho, collapse)) for name, rise, rho, collapse in SCENARIOS]


def render() -> str:
    lines = [
        f"| {WINDOW} validations, {round(100 * SCATTER)} points of scatter, {DRAWS} each | v5 | v4 |",
        "|---|---|---|",
    ]
    lines += [f"| {name} | {100 * v5:.1f} % | {100 * v4:.1f} % |" for name, v5, v4 in table()]
    lines.append(f"| whole rule, flat 250-epoch runs (500) | {100 * flat_run_rate():.1f} % | - |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(render())
