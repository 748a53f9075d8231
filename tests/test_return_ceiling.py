"""The return ceiling's variance decomposition (``probe`` section 4) against hand-computed values."""

import math

import numpy as np
import pytest

from sb3_clwpo.experiments.probe.return_ceiling import ceiling_stats


def test_ceiling_stats_by_hand() -> None:
    # Three states, two returns each; the critic's values 0, 2, 1.
    returns = np.array([[1.0, 3.0], [5.0, 9.0], [2.0, 2.0]])[..., None]
    q = np.array([[0.0], [2.0], [1.0]])
    stats = ceiling_stats(returns, q)
    # Within: var(1, 3) = 2, var(5, 9) = 8, var(2, 2) = 0 -> W = 10/3. State means 2, 7, 2: var 25/3, so
    # B = 25/3 - W/2 = 20/3 and the ceiling is sqrt(B / (B + W)) = sqrt(2/3).
    assert stats["ceiling"][0] == pytest.approx(math.sqrt(2.0 / 3.0), rel=1e-12)
    assert stats["mu_std"][0] == pytest.approx(math.sqrt(20.0 / 3.0), rel=1e-12)
    assert stats["noise_std"][0] == pytest.approx(math.sqrt(10.0 / 3.0), rel=1e-12)
    # cov(Q, means) = ((-1)(-5/3) + (1)(10/3) + 0) / 2 = 5/2, var(Q) = 1: corr(Q, mu) = 2.5 / sqrt(20/3).
    assert stats["q_mu_corr"][0] == pytest.approx(2.5 / math.sqrt(20.0 / 3.0), rel=1e-12)
    # Over the six samples: Q (0, 0, 2, 2, 1, 1) against G (1, 3, 5, 9, 2, 2): 30 / sqrt(4 * 390).
    assert stats["q_corr"][0] == pytest.approx(30.0 / math.sqrt(4.0 * 390.0), rel=1e-12)


def test_noise_free_returns_reach_the_ceiling_and_pure_noise_has_none() -> None:
    rng = np.random.default_rng(0)
    mu = rng.normal(size=(200, 1, 2))
    exact = ceiling_stats(np.repeat(mu, 3, axis=1), mu[:, 0])
    np.testing.assert_allclose(exact["ceiling"], 1.0)
    np.testing.assert_allclose(exact["q_mu_corr"], 1.0)
    np.testing.assert_allclose(exact["q_corr"], 1.0)
    np.testing.assert_allclose(exact["noise_std"], 0.0, atol=1e-12)

    # Returns that are noise around one value: nothing about the state predicts them.
    noise = ceiling_stats(rng.normal(size=(2000, 4, 2)), rng.normal(size=(2000, 2)))
    assert (noise["ceiling"] < 0.2).all() and (np.abs(noise["q_corr"]) < 0.05).all()

    # A critic that knows mu, against returns with noise of mu's own size: corr(Q, G) drops to the ceiling
    # (1/sqrt(2)), while corr(Q, mu) stays 1.
    noisy = ceiling_stats(mu.repeat(4, axis=1) + rng.normal(size=(200, 4, 2)) * mu.std(), mu[:, 0])
    np.testing.assert_allclose(noisy["ceiling"], 1 / math.sqrt(2.0), atol=0.1)
    np.testing.assert_allclose(noisy["q_corr"], noisy["ceiling"], atol=0.05)
    np.testing.assert_allclose(noisy["q_mu_corr"], 1.0, atol=0.1)


def test_ceiling_stats_needs_two_states_of_two_samples() -> None:
    with pytest.raises(ValueError, match=r">= 2 states of >= 2 samples"):
        ceiling_stats(np.zeros((1, 3, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r">= 2 states of >= 2 samples"):
        ceiling_stats(np.zeros((3, 1, 2)), np.zeros((3, 2)))


def test_command_line_defaults_are_the_module_defaults() -> None:
    # __main__ keeps its own copy so that --help does not import torch.
    from sb3_clwpo.experiments import __main__ as cli
    from sb3_clwpo.experiments.probe import return_ceiling

    assert (cli.DEFAULT_BRANCH_STATES, cli.DEFAULT_CONTINUATIONS) == (
        return_ceiling.DEFAULT_STATES,
        return_ceiling.DEFAULT_CONTINUATIONS,
    )
