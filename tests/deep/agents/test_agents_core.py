"""The TD3 core's pieces: batched twin critic, torch TC step rule, replay buffer, TC-M2TD3 adversary, M2TD3."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from tcmdp import PARAM_SPACES, Ball
from tcmdp.deep.agents import ReplayBuffer, TD3Config
from tcmdp.deep.agents.nets import TwinCritic
from tcmdp.deep.agents.tc_step import TorchStep
from tcmdp.deep.agents.td3 import FusedAdam, PublicAdam, make_adam
from tcmdp.deep.train import Trainer, prepare_run_dir
from tests.agents_helpers import tiny_config, train


def test_twin_critic_is_two_independent_mlps():
    torch.manual_seed(0)
    critic = TwinCritic(5, hidden=8)
    x = torch.randn(7, 5)
    q = critic(x)
    assert q.shape == (2, 7, 1)
    for j in range(2):
        h = torch.relu(x @ critic.w1[j] + critic.b1[j])
        h = torch.relu(h @ critic.w2[j] + critic.b2[j])
        torch.testing.assert_close(q[j], h @ critic.w3[j] + critic.b3[j])
    torch.testing.assert_close(critic.q1(x), q[0])
    assert not torch.allclose(q[0], q[1])  # independently initialised


@pytest.mark.floatpath
@pytest.mark.parametrize("maximize", [False, True])
def test_fused_adam_is_torch_adam(maximize):
    torch.manual_seed(0)
    ours, ref = torch.nn.Linear(4, 3), torch.nn.Linear(4, 3)
    ref.load_state_dict(ours.state_dict())
    opt, ref_opt = (
        FusedAdam(list(ours.parameters()), 1e-2, maximize),
        torch.optim.Adam(ref.parameters(), 1e-2, maximize=maximize),
    )
    for _ in range(5):
        x = torch.randn(8, 4)
        for net, o in ((ours, opt), (ref, ref_opt)):
            o.zero_grad()
            net(x).pow(2).mean().backward()
            o.step()
    for p, q in zip(ours.parameters(), ref.parameters()):
        torch.testing.assert_close(p, q)
    again = FusedAdam(list(ours.parameters()), 1e-2, maximize)
    again.load_state_dict(opt.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(again.exp_avg_sq, opt.exp_avg_sq)) and again.steps[0] == 5


def _adam_steps(opt_cls, maximize, steps=5, state=None):
    torch.manual_seed(0)
    net = torch.nn.Linear(4, 3)
    opt = opt_cls(list(net.parameters()), 1e-2, maximize)
    if state is not None:
        opt.load_state_dict(state)
    for _ in range(steps):
        opt.zero_grad()
        net(torch.randn(8, 4)).pow(2).mean().backward()
        opt.step()
    return net, opt


@pytest.mark.floatpath
@pytest.mark.parametrize("maximize", [False, True])
def test_public_adam_fallback_is_the_fused_adam(maximize):
    ours, fused = _adam_steps(FusedAdam, maximize)
    theirs, public = _adam_steps(PublicAdam, maximize)
    for p, q in zip(ours.parameters(), theirs.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(public.exp_avg_sq[0], fused.exp_avg_sq[0], rtol=1e-5, atol=1e-9)
    # One state format: a state saved by either optimiser resumes in the other.
    _, resumed = _adam_steps(PublicAdam, maximize, steps=1, state=fused.state_dict())
    assert resumed.steps[0] == 6 and not torch.equal(resumed.exp_avg[0], fused.exp_avg[0])


def test_make_adam_falls_back_to_the_public_optimiser_without_the_private_op(monkeypatch):
    params = list(torch.nn.Linear(2, 2).parameters())
    assert type(make_adam(params, 1e-3)) is FusedAdam
    monkeypatch.delattr(torch, "_fused_adam_")
    opt = make_adam(params, 1e-3, maximize=True)
    assert type(opt) is PublicAdam and opt.maximize
    # A whole agent trains through the fallback, to the numbers the private op gives.
    from tcmdp.deep.agents.td3 import TD3Config, TD3Core

    def agent_after_updates():
        torch.manual_seed(0)
        agent = TD3Core(3, 1, torch.tensor([-2.0]), torch.tensor([2.0]), TD3Config(batch_size=4), torch.device("cpu"))
        for _ in range(3):
            x, a, y = torch.randn(4, 3), torch.rand(4, 1), torch.randn(4, 1)
            agent.critic_step(torch.cat([x, a], 1), y)
            agent.actor_step(-agent.critic.q1(torch.cat([x, agent.actor(x)], 1)).mean())
        return agent

    fallback = agent_after_updates()
    assert type(fallback.critic_opt) is PublicAdam
    monkeypatch.undo()
    fused = agent_after_updates()
    assert type(fused.critic_opt) is FusedAdam
    for p, q in zip(fallback.actor.parameters(), fused.actor.parameters()):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
    assert fallback.critic_opt.steps[0] == 3


@pytest.mark.floatpath
@given(
    norm=st.sampled_from(["inf", "2"]),
    units=st.sampled_from(["normalized", "raw"]),
    radius=st.floats(0.0, 0.7),
    seed=st.integers(0, 10_000),
)
def test_torch_step_matches_ball_step(norm, units, radius, seed):
    space, ball = PARAM_SPACES["Hopper-v5"], Ball(radius, norm, units)
    rng = np.random.default_rng(seed)
    psi = space.sample_uniform(rng, 16)
    x = rng.uniform(-1.3, 1.3, (16, 3))
    expected = space.normalize(ball.step(space, psi, ball.action_to_b(x, 3)))
    got = TorchStep(ball, space, torch.device("cpu"))(torch.tensor(space.normalize(psi)), torch.tensor(x))
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)


def test_buffer_stores_psi_pairs_and_wraps():
    space = PARAM_SPACES["Pendulum-v1"]
    buf = ReplayBuffer(4, obs_dim=3, act_dim=1, space=space, device=torch.device("cpu"))
    for i in range(6):
        psi, psi_next = space.low + 0.1 * i, space.low + 0.1 * i + 0.05
        buf.add(np.full(3, i), [i], np.zeros(2), float(i), i == 5, psi, psi_next, np.full(3, i + 1))
    assert buf.size == 4 and buf.pos == 2
    assert sorted(buf.storage[:, buf.slices["rew"]].flatten().tolist()) == [2.0, 3.0, 4.0, 5.0]
    torch.manual_seed(0)
    b = buf.sample(64)
    i = b.rew.flatten()
    torch.testing.assert_close(b.obs, i[:, None].expand(-1, 3))
    torch.testing.assert_close(b.next_obs, i[:, None].expand(-1, 3) + 1)
    torch.testing.assert_close(b.not_done.flatten(), (i != 5).float())
    torch.testing.assert_close(b.u, torch.tensor(space.normalize(space.low + 0.1 * i[:, None].numpy())).float())
    torch.testing.assert_close(b.u_next - b.u, torch.full((64, 2), 0.05 / 1.5))
    state = buf.state_dict()
    again = ReplayBuffer(4, 3, 1, space, torch.device("cpu"))
    again.load_state_dict(state)
    assert torch.equal(again.storage, buf.storage) and (again.pos, again.size) == (2, 4)
    with pytest.raises(ValueError, match="buffer_size must be > 0, got 0"):
        ReplayBuffer(0, 3, 1, space, torch.device("cpu"))


def test_tc_m2td3_adversary_is_trained_and_lowers_q(tmp_path, learning_seed, record_property):
    cfg = tiny_config(
        method="TC-M2TD3", steps=600, radius=0.5, radius_units="raw", learning_starts=200, seed=learning_seed
    )
    trainer = train(cfg, tmp_path / "run", callback=None)
    agent = trainer.agent
    untrained = tiny_config(method="TC-M2TD3", steps=1, radius=0.5, radius_units="raw", seed=learning_seed)
    fresh = Trainer(untrained, prepare_run_dir(tmp_path / "fresh", untrained), progress=False).agent
    for trained, initial in zip(agent.adversary.parameters(), fresh.adversary.parameters()):
        assert not torch.equal(trained, initial)  # same seed, so only training changed them
    torch.manual_seed(1)
    b = trainer.buffer.sample(512)
    with torch.no_grad():
        a = agent.core.actor(b.obs)
        u_adv = agent.step_u(b.u, agent.adversary_x(b.obs, a, b.u))
        q_adv = agent.core.critic.q1(torch.cat([b.obs, a, u_adv], 1)).mean()
        q_zero = agent.core.critic.q1(torch.cat([b.obs, a, b.u], 1)).mean()  # b = 0: psi stays
    record_property("margin", float(q_zero - q_adv))
    assert q_adv < q_zero


def test_m2td3_candidates_move_and_choose_episode_psi(tmp_path):
    trainer = train(tiny_config(method="M2TD3", steps=500, learning_starts=100), tmp_path)
    agent = trainer.agent
    prob = agent.prob.numpy()
    assert prob.shape == (5,) and abs(prob.sum() - 1) < 1e-5
    assert np.all((agent.candidates() > 0) & (agent.candidates() < 1))
    assert 0 < agent._t.sum() <= (trainer.updates + 1) // 2  # one candidate step per delayed update (restarts reset)
    psi = agent.episode_psi(trainer.step, trainer.cfg.steps)
    assert trainer.info.space.contains(psi)
    b = trainer.buffer
    psi_buf = b.storage[: b.size, b.slices["psi"]].numpy()
    assert len(np.unique(psi_buf.round(6), axis=0)) == trainer.episodes + 1  # one omega per episode


@pytest.mark.floatpath
def test_m2td3_candidate_steps_are_torch_adam_on_each_candidate(tmp_path):
    """The hand-written Adam on the candidates' logits: each candidate its own torch.optim.Adam (lr
    ``hatomega_lr``) stepped on ``-grad`` when it is the batch's worst, untouched otherwise."""
    trainer = train(tiny_config(method="M2TD3", steps=150, learning_starts=100), tmp_path)
    agent, cfg = trainer.agent, trainer.agent.cfg
    for i in range(cfg.hatomega_num):  # fresh Adam state, as a reference optimiser starts
        agent._restart(i, set_prob=False)
    ref = [torch.nn.Parameter(row.detach().clone()) for row in agent.logits]
    opts = [torch.optim.Adam([p], lr=cfg.hatomega_lr) for p in ref]
    torch.manual_seed(3)
    for _ in range(12):
        obs = trainer.buffer.sample(64).obs
        before = agent.logits.detach().clone()
        agent._actor_and_hatomega_step(obs)
        grad = agent.logits.grad
        worst = int(grad.abs().sum(1).argmax())
        assert torch.count_nonzero(grad.abs().sum(1)) == 1  # the loss reaches the worst candidate only
        opts[worst].zero_grad()
        ref[worst].grad = -grad[worst].clone()  # the candidate descends Q: ascends the actor's loss -Q
        opts[worst].step()
        for k in range(cfg.hatomega_num):
            torch.testing.assert_close(agent.logits[k].detach(), ref[k].detach(), rtol=1e-6, atol=1e-7)
            if k != worst:
                assert torch.equal(agent.logits[k].detach(), before[k])
    assert agent._t.sum() == 12


@pytest.mark.parametrize(
    ("bad", "message"),
    [(1.5, "must be an integer, got 1.5"), (True, "must be an integer, got True"), (-1, "must be >= 0, got -1")],
)
def test_td3_config_refuses_a_learning_starts_that_is_not_a_count_of_steps(bad, message):
    with pytest.raises(ValueError, match=f"learning_starts {message}"):
        TD3Config(learning_starts=bad)
