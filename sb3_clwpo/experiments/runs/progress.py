"""
``EpisodeProgressBar``: a progress bar over team episodes.

SB3's ``progress_bar=True`` counts timesteps towards ``total_timesteps``; the CLI trains for a number
of episodes with an unreachable timestep budget, so its bar would never move visibly.
"""

from typing import Any, Protocol

from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm


class EpisodeCounter(Protocol):
    """Anything that counts finished team episodes (``TeamEpisodeLogger``, ``SharedPolicyEpisodeLogger``)."""

    n_episodes: int


class EpisodeProgressBar(BaseCallback):
    """
    Show ``counter.n_episodes`` out of ``total`` episodes.

    Put it after the callback that counts, so the bar sees each step's episodes.

    :param counter: The callback that counts episodes
    :param total: Episodes the run trains for
    :param description: Text in front of the bar
    """

    def __init__(self, counter: EpisodeCounter, total: int, description: str = "") -> None:
        super().__init__()
        self.counter = counter
        self.total = total
        self.description = description
        self.bar: Any = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(total=self.total, desc=self.description, unit="episode", dynamic_ncols=True)

    def _on_step(self) -> bool:
        done = min(self.counter.n_episodes, self.total)
        if done > self.bar.n:
            self.bar.update(done - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
