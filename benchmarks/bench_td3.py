"""TD3 training speed against an in-run eager reference, and replay-buffer memory (issue 5).

The reference is a plain eager-torch TD3 loop of the same shape as CleanRL's ``td3_continuous_action.py``
(written out below): ``gymnasium.make("Hopper-v5")``, two separate ``nn.Sequential``-style Q-networks, default
Adam, a numpy replay buffer sampled into fresh tensors every step, one update per env step, the actor every
second step, parameter-by-parameter Polyak copies, and a loss read back every 100 steps for logging.
Ours is ``deep.train.Trainer`` (the code ``tcmdp train`` runs) with TD3 and every TC method.

Both use the paper's hyper-parameters (256-256 MLPs, batch 256). Each measurement fills the buffer with
``--learning-starts`` random steps and then times ``--steps`` env-steps *after* learning starts (env step,
action inference, buffer write, sample, update). The CPU is shared with other jobs, so configurations are
interleaved, repeated ``--repeats`` times, and medians reported.

    python benchmarks/bench_td3.py                  # full table (a few minutes)
    python benchmarks/bench_td3.py --steps 300 --repeats 1 --methods TD3   # smoke run
"""

from __future__ import annotations

import argparse
import copy
import os
import resource
import statistics
import time
from tempfile import TemporaryDirectory

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from deep.agents import METHODS, ReplayBuffer, TD3Config
from deep.envs import make_env
from deep.train import TrainConfig, Trainer
from tcmdp import PARAM_SPACES

TC_METHODS = [name for name, m in METHODS.items() if m.nature == "tc"]


# --- the eager reference (CleanRL td3_continuous_action.py shape) -------------------------------------------
class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        x = torch.cat([x, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


class RefActor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc_mu = nn.Linear(256, act_dim)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc2(F.relu(self.fc1(x))))
        return torch.tanh(self.fc_mu(x)) * self.action_scale + self.action_bias


def reference_sps(env_id: str, learning_starts: int, steps: int, seed: int) -> float:
    """Env-steps/s of the eager reference over ``steps`` steps after ``learning_starts`` random ones."""
    gamma, tau, policy_noise, noise_clip, expl, batch, policy_frequency = 0.99, 0.005, 0.2, 0.5, 0.1, 256, 2
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    env = gym.make(env_id)
    low, high = env.action_space.low, env.action_space.high
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    actor = RefActor(obs_dim, act_dim, low, high)
    qf1, qf2 = QNetwork(obs_dim, act_dim), QNetwork(obs_dim, act_dim)
    qf1_target, qf2_target, target_actor = copy.deepcopy(qf1), copy.deepcopy(qf2), copy.deepcopy(actor)
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=3e-4)
    actor_optimizer = torch.optim.Adam(list(actor.parameters()), lr=3e-4)
    total = learning_starts + steps
    buf = {
        "obs": np.zeros((total, obs_dim), np.float32),
        "next_obs": np.zeros((total, obs_dim), np.float32),
        "actions": np.zeros((total, act_dim), np.float32),
        "rewards": np.zeros(total, np.float32),
        "dones": np.zeros(total, np.float32),
    }
    obs, _ = env.reset(seed=seed)
    start = None
    for global_step in range(total):
        if global_step == learning_starts:
            start = time.perf_counter()
        if global_step < learning_starts:
            actions = env.action_space.sample()
        else:
            with torch.no_grad():
                actions = actor(torch.Tensor(obs).unsqueeze(0))[0]
                actions += torch.normal(0, actor.action_scale * expl)
                actions = actions.cpu().numpy().clip(low, high)
        next_obs, reward, terminated, truncated, _ = env.step(actions)
        for key, value in zip(buf, (obs, next_obs, actions, reward, terminated)):
            buf[key][global_step] = value
        obs = next_obs if not (terminated or truncated) else env.reset()[0]
        if global_step > learning_starts:
            idx = rng.integers(0, global_step + 1, batch)
            data_obs, data_next, data_act = (torch.tensor(buf[k][idx]) for k in ("obs", "next_obs", "actions"))
            data_rew, data_done = torch.tensor(buf["rewards"][idx]), torch.tensor(buf["dones"][idx])
            with torch.no_grad():
                clipped_noise = (torch.randn_like(data_act) * policy_noise).clamp(-noise_clip, noise_clip)
                next_state_actions = (target_actor(data_next) + clipped_noise * target_actor.action_scale).clamp(
                    torch.tensor(low), torch.tensor(high)
                )
                qf1_next_target = qf1_target(data_next, next_state_actions)
                qf2_next_target = qf2_target(data_next, next_state_actions)
                min_qf_next_target = torch.min(qf1_next_target, qf2_next_target)
                next_q_value = data_rew + (1 - data_done) * gamma * min_qf_next_target.view(-1)
            qf1_a_values = qf1(data_obs, data_act).view(-1)
            qf2_a_values = qf2(data_obs, data_act).view(-1)
            qf_loss = F.mse_loss(qf1_a_values, next_q_value) + F.mse_loss(qf2_a_values, next_q_value)
            q_optimizer.zero_grad()
            qf_loss.backward()
            q_optimizer.step()
            if global_step % policy_frequency == 0:
                actor_loss = -qf1(data_obs, actor(data_obs)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                for net, target in ((actor, target_actor), (qf1, qf1_target), (qf2, qf2_target)):
                    for param, target_param in zip(net.parameters(), target.parameters()):
                        target_param.data.copy_(tau * param.data + (1 - tau) * target_param.data)
            if global_step % 100 == 0:
                qf_loss.item()  # CleanRL logs losses every 100 steps
    return steps / (time.perf_counter() - start)


# --- ours ----------------------------------------------------------------------------------------------------
def ours_sps(env_id: str, method: str, learning_starts: int, steps: int, seed: int) -> float:
    """Env-steps/s of ``deep.train.Trainer`` over the steps after ``learning_starts``."""
    cfg = TrainConfig(
        env=env_id, method=method, steps=learning_starts + steps, seed=seed, log_every=learning_starts,
        checkpoint_every=10**9, td3=TD3Config(learning_starts=learning_starts),
    )  # fmt: skip
    marks: dict[int, float] = {}
    with TemporaryDirectory() as tmp:
        trainer = Trainer(cfg, tmp, progress=False)
        trainer.save_checkpoint = lambda: None  # time the training loop, not the final checkpoint write
        trainer.run(callback=lambda t, row: marks.setdefault(t.step, time.perf_counter()))
        end = time.perf_counter()
    return steps / (end - marks[learning_starts])


# --- memory ------------------------------------------------------------------------------------------------
def buffer_memory(env_id: str, variant: str, capacity: int) -> tuple[float, float]:
    """(bytes of the storage, peak RSS growth after writing every page), both in MiB."""
    env = make_env(env_id, variant=variant)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    buf = ReplayBuffer(capacity, obs_dim, act_dim, PARAM_SPACES[env_id], torch.device("cpu"))
    buf.storage.fill_(1.0)
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    nbytes = buf.nbytes
    del buf
    return nbytes / 2**20, (after - before) / 1024


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=1500, help="timed env-steps after learning starts")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--methods", nargs="+", default=["TD3", *TC_METHODS])
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--capacity", type=int, default=1_000_000, help="buffer size for the memory table")
    parser.add_argument("--no-memory", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, {args.env}, {args.steps} timed steps after "
          f"{args.learning_starts} random ones, {args.repeats} interleaved repeats (medians)", flush=True)  # fmt: skip
    results: dict[str, list[float]] = {"reference": [], **{m: [] for m in args.methods}}
    for rep in range(args.repeats):
        for name in results:
            if name == "reference":
                sps = reference_sps(args.env, args.learning_starts, args.steps, seed=rep)
            else:
                sps = ours_sps(args.env, name, args.learning_starts, args.steps, seed=rep)
            results[name].append(sps)
            print(f"  repeat {rep}: {name:<18} {sps:7.1f} steps/s", flush=True)
    ref = statistics.median(results["reference"])
    print("\n| method | env-steps/s (median) | vs eager reference | target |\n|---|---|---|---|")
    print(f"| eager reference (CleanRL shape) | {ref:.0f} | 1.00x | |")
    ok = True
    for name in args.methods:
        sps = statistics.median(results[name])
        target = 1.25 if name == "TD3" else 0.6
        ok &= sps / ref >= target
        print(f"| ours: {name} | {sps:.0f} | {sps / ref:.2f}x | >= {target}x |")
    if not args.no_memory:
        print(f"\n| buffer ({args.capacity:,} transitions) | variant | storage MiB | peak RSS growth MiB |")
        print("|---|---|---|---|")
        for env_id in ("Hopper-v5", "HumanoidStandup-v5"):
            for variant in ("vanilla", "stacked"):
                nbytes, rss = buffer_memory(env_id, variant, args.capacity)
                print(f"| {env_id} | {variant} | {nbytes:.0f} | {rss:.0f} |")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
