"""Learning checks (slow): each robust method's agent learns Pendulum-v1 against its own nature, as TD3 does
(``test_agents_learning.py``). Each takes its seed from ``learning_seed`` and passes for every seed."""

from __future__ import annotations

import pytest
from agents_helpers import LEARNED, train_until_learned

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("method", ["M2TD3", "RARL", "TC-M2TD3"])
def test_a_robust_method_learns_pendulum_against_its_nature(tmp_path, method, learning_seed, record_property):
    # Their natures make the task harder than TD3's nominal pendulum, so they get a larger budget.
    _, means = train_until_learned(tmp_path, method, 25_000, learning_seed)
    record_property("margin", float(means[-1] - LEARNED))
    assert means[0] < -900 and means[-1] > LEARNED, means
