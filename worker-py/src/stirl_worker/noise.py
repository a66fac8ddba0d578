"""Temporally correlated exploration noise (`sac.noise_correlation`).

SAC samples `tanh(mu + std * eps)` with `eps` drawn afresh every step. With correlation
`rho`, each env's `eps` follows an AR(1) process within an episode instead,

    eps_t = rho * eps_{t-1} + sqrt(1 - rho^2) * xi_t,    xi_t ~ N(0, I),

whose every step is still N(0, I) (so the policy's log-probabilities are unchanged) but
which keeps pushing the same way for about 1 / (1 - rho) steps: the discrete
Ornstein-Uhlenbeck noise of DDPG, as a stand-in for SAC's white noise (the colored-noise
exploration of Eberhard et al., 2023). A new episode starts from a fresh draw.
"""

from __future__ import annotations

import numpy as np


def next_noise(
    previous: list[np.ndarray | None], rho: float, act_dim: int, rng: np.random.Generator
) -> np.ndarray:
    """This step's standard normal noise, shape [len(previous), act_dim], for envs whose
    last noise is `previous` (None at an episode's first step). rho = 0 is white noise
    and draws exactly what `Actor.sample` would."""
    fresh = rng.standard_normal((len(previous), act_dim))
    if rho:
        keep = np.sqrt(1.0 - rho * rho)
        for i, prev in enumerate(previous):
            if prev is not None:
                fresh[i] = rho * prev + keep * fresh[i]
    return fresh
