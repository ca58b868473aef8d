"""How well can the observation's bird's-eye grid tell what each move would reveal? (issue 23)

A supervised probe, outside RL: states from an agent's own play (epsilon-greedy around it, so
that they vary), each labelled with the env's ``peek`` for every legal action (simulator-only
labels: the probe measures what is *readable*, it is not a policy). Two readers of the same
grid (``EgoRaster``: 27 x 27 cells in the agent's frame, log(1 + count) per point class and the
trail's recency), trained the same way on log(1 + gain):

- ``global``: one grid around the agent, the CNN's features -> six predictions (the RL gain
  head's input, without the point network);
- ``pose``: one grid per action, drawn around the pose that action leads to (the cloud moved by
  the action's known pose change: one cell, or a quarter turn), one shared CNN -> one
  prediction per grid. What a move reveals is what lies ahead of the pose it leads to, so the
  same reader serves every action;
- ``pose_local``: the same at a finer, local grid (``--local-extent``).

Reported on held-out layouts: the share of states with some gain where the reader's legal
argmax gains the most (greedy's own share is 100 %), the within-state correlation, and the
points per step the reader's argmax leaves on the table. CPU seconds per reader beside. Then
each trained reader plays (``--play-episodes`` layouts from ``--play-seed``, 100 steps, masked):
alone, its legal argmax every step (greedy on what the observation shows, not on the scene), and
first before the agent (the reader's argmax while it promises ``--threshold`` points or more,
the agent's own play after: ``evaluation.GainFirst``'s rule with this reader).

    python scripts/gain_probe.py --agent pretrained/rainbow/SearchCoverage-v0_1/SearchCoverage-v0.zip \
        --train-seed 3000 --train-episodes 100 --test-seed 3500 --test-episodes 20 \
        --out results/gain_probe/probe.json
"""
import argparse
import json
import os
import resource
import time

import numpy as np
import torch as th
from torch import nn

from sb3_pointcloud.cli import agent_env_kwargs
from sb3_pointcloud.evaluation import EpsilonGreedy, GainFirst, load_agent, run_agent
from sb3_pointcloud.experiment import make_env
from sb3_pointcloud.extractor import EgoRaster, _to_agent_frame, action_pose_changes
from sb3_pointcloud.io import atomic_write
from sb3_pointcloud.masks import env_masks
from sb3_pointcloud.point_ops import to_pose_frame
from search_coverage_envs.contract import ObsLayout, scale


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def collect(agent_spec: str, seed: int, episodes: int, steps: int, epsilon: float):
    """Observations (S, N, C), legal masks (S, A) and peeked gains (S, A; 0 where illegal)."""
    env = make_env("SearchCoverage-v0", agent_env_kwargs(agent_spec, {}, steps), steps)
    agent = EpsilonGreedy(load_agent(agent_spec, env, seed=seed), epsilon, int(env.action_space.n), seed=seed)
    peek = env.get_wrapper_attr("peek")
    obs_l, mask_l, gain_l = [], [], []
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        agent.reset()
        for _ in range(steps):
            legal = env_masks(env)
            obs_l.append(obs.copy())
            mask_l.append(legal.copy())
            gain_l.append([peek(a) if legal[a] else 0.0 for a in range(len(legal))])
            action, _ = agent.predict(obs, deterministic=True, action_masks=legal)
            obs, _, terminated, truncated, _ = env.step(int(action))
            if terminated or truncated:
                break
    grid = env.unwrapped.grid_shape
    return np.stack(obs_l), np.stack(mask_l), np.asarray(gain_l, dtype=np.float32), grid


def pose_changes(grid_shape) -> tuple[tuple[float, float, int], ...]:
    """Each action's pose change in the agent's frame, for a grid of this shape."""
    return action_pose_changes(1.0 / scale(grid_shape))


class Reader(nn.Module):
    def __init__(self, layout: ObsLayout, size: int, extent: float, outputs: int, changes=None):
        super().__init__()
        self.raster = EgoRaster(layout, size, extent, 128)
        self.head = nn.Linear(128, outputs)
        self.changes = changes

    def forward(self, obs: th.Tensor) -> th.Tensor:
        _, ego = _to_agent_frame(obs)
        mask = obs[..., -1] > 0.5
        if self.changes is None:
            return self.head(self.raster(obs, ego, mask))  # (B, A)
        out = [self.head(self.raster(obs, to_pose_frame(ego, *c), mask)) for c in self.changes]
        return th.cat(out, dim=-1)  # (B, A)


class ReaderAgent:
    """A reader as an agent: its legal argmax every step (``alone``)."""

    accepts_action_masks = True

    def __init__(self, reader: Reader):
        self.reader = reader

    def predict_gains(self, observation) -> np.ndarray:
        """(1, A) predicted points, as ``Rainbow.predict_gains``: what ``GainFirst`` reads."""
        with th.no_grad():
            return np.expm1(self.reader(th.as_tensor(observation[None])).numpy())

    def predict(self, observation, state=None, episode_start=None, deterministic=True, action_masks=None):
        legal = np.asarray(action_masks, bool).reshape(-1)
        return np.int64(np.where(legal, self.predict_gains(observation)[0], -np.inf).argmax()), state


class ReaderFirst(ReaderAgent):
    """The model's own play behind this reader: ``GainFirst``'s rule with the reader's gains."""

    has_gain_head = True

    def __init__(self, reader: Reader, model):
        super().__init__(reader)
        self.model = model

    def predict(self, observation, state=None, episode_start=None, deterministic=True, action_masks=None):
        return self.model.predict(observation, state, episode_start, deterministic, action_masks=action_masks)


def play(agent, spec: str, seed: int, episodes: int, steps: int) -> dict:
    env = make_env("SearchCoverage-v0", agent_env_kwargs(spec, {}, steps), steps)
    pts = run_agent(agent, env, episodes, steps, seed)["points"].astype(np.float64)
    return {"step_100": round(float(pts[:, -1].mean()), 2), "area": round(float(pts[:, 1:].mean()), 2)}


def reading(pred: np.ndarray, masks: np.ndarray, gains: np.ndarray) -> dict:
    legal_pred = np.where(masks, pred, -np.inf)
    pick = legal_pred.argmax(1)
    best = np.where(masks, gains, -np.inf).max(1)
    taken = gains[np.arange(len(gains)), pick]
    some = best > 0
    corr = []
    for p, g, m in zip(pred, gains, masks):
        if m.sum() >= 2 and np.std(p[m]) > 0 and np.std(g[m]) > 0:
            corr.append(np.corrcoef(p[m], g[m])[0, 1])
    return {"best_share": float((taken[some] >= best[some]).mean()), "lost_per_step": float((best - taken)[some].mean()),
            "offered_per_step": float(best[some].mean()), "corr": float(np.mean(corr)), "states": int(some.sum())}


def train(reader: Reader, data, test, epochs: int, batch: int, lr: float, seed: int) -> dict:
    obs, masks, gains = (th.as_tensor(x) for x in data)
    target = th.log1p(gains)
    opt = th.optim.Adam(reader.parameters(), lr=lr)
    gen = th.Generator().manual_seed(seed)
    start = cpu_seconds()
    curve = []
    for epoch in range(epochs):
        reader.train()
        for idx in th.randperm(len(obs), generator=gen).split(batch):
            pred = reader(obs[idx])
            m = masks[idx]
            loss = ((pred - target[idx]) ** 2 * m).sum() / m.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
        reader.eval()
        with th.no_grad():
            pred = th.cat([reader(o) for o in th.as_tensor(test[0]).split(256)]).numpy()
        row = {"epoch": epoch + 1, "cpu_seconds": round(cpu_seconds() - start, 1), **reading(pred, test[1], test[2])}
        curve.append(row)
        print(f"  epoch {epoch + 1}: most-gaining {100 * row['best_share']:.1f} %, corr {row['corr']:.2f}, "
              f"lost {row['lost_per_step']:.2f} / {row['offered_per_step']:.2f}, {row['cpu_seconds']:.0f} CPU s", flush=True)
    return {"curve": curve, "final": curve[-1]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agent", required=True, help="the model .zip whose play gives the states")
    p.add_argument("--epsilon", type=float, default=0.2, help="random legal steps around the agent")
    p.add_argument("--train-seed", type=int, default=3000)
    p.add_argument("--train-episodes", type=int, default=100)
    p.add_argument("--test-seed", type=int, default=3500)
    p.add_argument("--test-episodes", type=int, default=20)
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--size", type=int, default=27)
    p.add_argument("--local-extent", type=float, default=1.2)
    p.add_argument("--readers", nargs="+", default=["global", "pose", "pose_local"])
    p.add_argument("--play-seed", type=int, default=1000)
    p.add_argument("--play-episodes", type=int, default=30, help="0: no play")
    p.add_argument("--threshold", type=float, default=4.0, help="points: the reader first while it promises this")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    th.set_num_threads(1)
    t0 = time.time()
    data = collect(args.agent, args.train_seed, args.train_episodes, args.steps, args.epsilon)
    test = collect(args.agent, args.test_seed, args.test_episodes, args.steps, args.epsilon)
    grid = data[3]
    print(f"states: {len(data[0])} train, {len(test[0])} test ({time.time() - t0:.0f} s)", flush=True)
    layout = ObsLayout.of_space(make_env("SearchCoverage-v0", agent_env_kwargs(args.agent, {}, args.steps),
                                         args.steps).observation_space)
    builds = {"global": (2.0, None), "pose": (2.0, pose_changes(grid)), "pose_local": (args.local_extent, pose_changes(grid))}
    rows = {}
    for name in args.readers:
        th.manual_seed(0)
        extent, changes = builds[name]
        reader = Reader(layout, args.size, extent, 6 if changes is None else 1, changes)
        print(f"{name} (extent {extent})", flush=True)
        rows[name] = train(reader, data[:3], test[:3], args.epochs, args.batch, args.lr, 0)
        if args.play_episodes:
            reader.eval()
            model = load_agent(args.agent, make_env("SearchCoverage-v0", agent_env_kwargs(args.agent, {}, args.steps),
                                                    args.steps))
            first = GainFirst(ReaderFirst(reader, model), args.threshold, 6)
            for mode, agent in (("alone", ReaderAgent(reader)), ("first", first)):
                rows[name][f"play_{mode}"] = play(agent, args.agent, args.play_seed, args.play_episodes, args.steps)
                print(f"  plays {mode}: {rows[name][f'play_{mode}']}", flush=True)
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        meta = {k: getattr(args, k) for k in vars(args)}
        meta["train_states"], meta["test_states"] = len(data[0]), len(test[0])
        atomic_write(args.out, lambda f: json.dump({"meta": meta, "readers": rows}, f, indent=1))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
