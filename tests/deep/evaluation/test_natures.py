"""The nature-policy interface of the TC worst case: the episode loop and the zero nature."""

import numpy as np

from tcmdp import Ball
from tcmdp.deep.envs import make_env
from tcmdp.deep.evaluation.natures import ZeroNature, nature_episodes


class Recording(ZeroNature):
    """The zero nature, recording the psi it saw at every step."""

    def __init__(self, d: int) -> None:
        super().__init__(d)
        self.psis: list[np.ndarray] = []

    def act(self, env, obs, a, info):
        self.psis.append(info["psi"])
        return super().act(env, obs, a, info)


def test_zero_nature_keeps_psi_0_and_episodes_repeat_by_seed():
    env = make_env("Pendulum-v1", nature="tc", ball=Ball(0.1), max_episode_steps=20)
    policy = lambda obs: np.full((len(obs), 1), 0.5, dtype=np.float32)  # noqa: E731
    nature = Recording(2)
    first = nature_episodes(env, policy, nature, first_seed=7, n=2)
    assert first.shape == (2,) and np.all(first < 0)  # Pendulum's reward is a cost, never positive
    assert len(nature.psis) == 40
    assert np.array_equal(np.ptp(np.array(nature.psis[:20]), axis=0), [0.0, 0.0])
    assert not np.array_equal(nature.psis[0], nature.psis[20])  # each seed draws its own psi_0
    np.testing.assert_array_equal(nature_episodes(env, policy, ZeroNature(2), first_seed=7, n=2), first)
