"""Learner speed: one full double-DQN C51 update at batch 32 with 512 points, on this CPU.

An update is: the online net forward + backward on the observations, the online and target
forwards on the next observations (double-DQN action choice, target distribution), the
categorical projection, the cross-entropy loss and an Adam step. Ours is timed in several
configurations; the naive public-style reference (benchmarks/naive_pct.py) in the same run.

    python benchmarks/learner_update.py [--updates 6] [--archs Cs256s128h8 Cs32h4] [--batch 32]

``--batch 64`` times the update at twice the batch: with updates half as often (train_freq 8
instead of 4) the samples per env step stay the same, so samples/s = batch x updates/s
compares the two.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import statistics
import sys
import time
import warnings

import numpy as np
import torch as th
from _report import emit

sys.path.insert(0, os.path.dirname(__file__))
from naive_pct import NaivePCT  # noqa: E402

from sb3_pointcloud.algorithms import categorical_projection  # noqa: E402
from sb3_pointcloud.arch import ArchSpec  # noqa: E402
from sb3_pointcloud.extractor import CPU_PRESET, PointCloudExtractor  # noqa: E402
from sb3_pointcloud.policies import DuelingHead  # noqa: E402
from search_coverage_envs.search_coverage import SearchCoverageEnv  # noqa: E402

B, N_ATOMS, V_MIN, V_MAX, GAMMA = 32, 51, 0.0, 415.0, 0.99


def observations(n: int, seed: int = 0, fill: bool = False) -> th.Tensor:
    """Real env observations (640 x 380 sensor) from steps 30..65 of random walks.

    With ``fill``, every padding row is replaced by a jittered copy of a valid point, so all
    513 rows are valid: the worst case, a cloud at the 512-point cap.
    """
    env = SearchCoverageEnv()
    rng = np.random.default_rng(seed)
    out = []
    ep = seed
    while len(out) < n:
        env.reset(seed=ep)
        ep += 1
        for t in range(65):
            obs, _, term, trunc, _ = env.step(rng.choice(np.flatnonzero(env.action_masks())))
            if t >= 30 and len(out) < n:
                out.append(obs)
            if term or trunc:
                break
    obs = np.stack(out)
    if fill:
        for o in obs:
            n_valid = int(o[:, -1].sum())
            src = rng.integers(1, n_valid, size=len(o) - n_valid)
            o[n_valid:] = o[src]
            o[n_valid:, :3] += rng.normal(scale=0.01, size=(len(src), 3)).astype(np.float32)
    return th.as_tensor(obs)


class Ours(th.nn.Module):
    def __init__(self, space, arch, **kw):
        super().__init__()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self.ex = PointCloudExtractor(space, arch=arch, **kw)
        self.head = DuelingHead(self.ex.features_dim, 6, N_ATOMS, [256], th.nn.ReLU)

    def forward(self, obs):
        return self.head(self.ex(obs))


def make_update(online, target, support, share_knn: bool):
    opt = th.optim.Adam(online.parameters(), lr=6.25e-5, eps=1.5e-4)
    if share_knn:  # as a policy does: one neighbour cache for the online and the target extractor
        target.ex.neighbour_cache = online.ex.neighbour_cache

    def update(obs, next_obs, actions, rewards, dones):
        rows = th.arange(len(obs))
        with th.no_grad():
            ctx = online.ex.neighbour_cache.active() if share_knn else contextlib.nullcontext()
            with ctx:
                next_a = (online(next_obs).softmax(-1) * support).sum(-1).argmax(1)  # (B,)
                next_p = target(next_obs).softmax(-1)[rows, next_a]  # (B, Z)
            m = categorical_projection(next_p.float(), rewards[:, None], dones[:, None],
                                       th.full((len(obs), 1), GAMMA), support)
        logits = online(obs)[rows, actions].float()  # (B, Z)
        loss = -(m * logits.log_softmax(-1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        return float(loss.detach())

    return update


def time_updates(update, batches, n: int) -> float:
    update(*batches[0])  # warm-up
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        update(*batches[(i + 1) % len(batches)])
        times.append(time.perf_counter() - t0)
    return 1.0 / statistics.median(times)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--updates", type=int, default=6)
    p.add_argument("--archs", nargs="+", default=["Cs256s128h8"])
    p.add_argument("--no-cpu-preset", action="store_true", help="skip the CPU preset (extractor.CPU_PRESET)")
    p.add_argument("--skip-naive", action="store_true")
    p.add_argument("--fill", action="store_true", help="every one of the 513 rows valid (a full cloud)")
    p.add_argument("--extractor-kwargs", default=None,
                   help='JSON for every arch, e.g. the study widths \'{"k": 20, "embed_dim": 32, "block_dims": [64, 64], '
                        '"attn_dim": 64, "egocentric": true}\' (default: the paper widths)')
    p.add_argument("--configs", nargs="+", default=None, choices=["fp32", "fp32+shared_knn", "bf16+shared_knn"],
                   help="which configurations to time (default: all three)")
    p.add_argument("--batch", type=int, default=B, help=f"transitions per update (default {B})")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.batch < 1:
        p.error(f"--batch must be >= 1, got {args.batch}")
    batch = args.batch
    th.manual_seed(0)
    pool = observations(4 * batch, fill=args.fill)
    space = SearchCoverageEnv(sensor_resolution=(8, 6)).observation_space
    support = th.linspace(V_MIN, V_MAX, N_ATOMS)
    g = th.Generator().manual_seed(0)
    batches = []
    for _ in range(3):
        i = th.randint(len(pool), (batch,), generator=g)
        j = th.randint(len(pool), (batch,), generator=g)
        batches.append((pool[i], pool[j], th.randint(6, (batch,), generator=g), th.rand(batch, generator=g) * 10,
                        (th.rand(batch, generator=g) < 0.05).float()))
    n_valid = float(pool[..., -1].sum(1).mean())
    res = {"fill": args.fill, "batch": batch, "rows": pool.shape[1], "mean_valid_rows": round(n_valid, 1), "threads": th.get_num_threads(),
           "updates_per_s": {}}
    configs = [("fp32", {}, False), ("fp32+shared_knn", {}, True), ("bf16+shared_knn", {"bf16": True}, True)]
    configs = [c for c in configs if args.configs is None or c[0] in args.configs]
    widths = json.loads(args.extractor_kwargs) if args.extractor_kwargs else {}
    if widths:
        res["extractor_kwargs"] = widths
    for arch in args.archs:
        n_blocks = len(ArchSpec.parse(arch).blocks)
        arch_widths = {**widths, "block_dims": tuple(widths["block_dims"][: max(n_blocks, 1)])} if "block_dims" in widths \
            else widths
        for name, kw, share in configs:
            online = Ours(space, arch, **arch_widths, **kw)
            target = copy.deepcopy(online).eval()
            rate = time_updates(make_update(online, target, support, share), batches, args.updates)
            res["updates_per_s"][f"{arch} {name}"] = round(rate, 2)
            print(f"{arch:14s} {name:18s} {rate:7.2f} updates/s", flush=True)
    if not args.no_cpu_preset:
        kw = dict(CPU_PRESET)
        online = Ours(space, kw.pop("arch"), **kw)
        target = copy.deepcopy(online).eval()
        rate = time_updates(make_update(online, target, support, True), batches, 5 * args.updates)
        res["updates_per_s"][f"cpu preset {CPU_PRESET['arch']} fp32+shared_knn"] = round(rate, 2)
        print(f"cpu preset {CPU_PRESET} {rate:7.2f} updates/s", flush=True)
    if not args.skip_naive:
        online = NaivePCT()
        target = copy.deepcopy(online).eval()
        rate = time_updates(make_update(online, target, support, False), batches, max(3, args.updates // 2))
        res["updates_per_s"]["naive Cs256s128h8"] = round(rate, 3)
        print(f"{'naive':14s} {'fp32':18s} {rate:7.3f} updates/s", flush=True)
        for key, v in list(res["updates_per_s"].items()):
            if key.startswith("Cs256s128h8"):
                res.setdefault("ratio_vs_naive", {})[key] = round(v / rate, 1)
    emit(res, args.json)


if __name__ == "__main__":
    main()
