"""Where a default training run's CPU goes: a cost model, measured part by part.

Builds the shipped default (``zoo_configs/rainbow.yml``, as ``train_throughput.py`` does, with
its weight average), fills ``--warmup`` steps, then runs ``--steps`` env steps of ``learn()``
with the CPU time of each part taken by the thread's own clock (``time.thread_time``; one torch
thread, so each op runs in this thread). Parts nest; each one's time excludes the parts inside it:

- per env step: the env step (``VecEnv.step``), the peek labels (six ``peek``), the masks, the
  acting forward (one network forward, when the step does not explore), the replay add (the
  codec and the kept neighbours), and the Python between them (SB3's loop, the callbacks' calls,
  logging): the segment's total minus its parts;
- per update: the replay sample, the forward (the losses: online with gradients, online and
  target on the next observations), the backward, the optimizer (clipping and Adam), the
  priorities, and the weight average;
- per target copy (every ``target_update_interval`` env steps): SB3's ``polyak_update`` of the
  target net, timed on its own after the segment (median of 5; a segment shorter than the
  interval may hold none).

Each part's mean per call is multiplied by its calls in one default run (50,000 env steps,
11,250 updates; acting forwards from the exploration schedule: steps that do not explore), which
gives the CPU-minutes a part costs a seed. Beside them, in the same process: the FLOPs of one
update (torch's FlopCounterMode: forward and backward), the FLOP/s the update reaches, and the
core's fp32 GEMM rate (1024^3, median of 5), the floor that the FLOPs allow.

    python benchmarks/cost_model.py [--steps 2000] [--warmup 1000] [--preset NAME] [--json PATH]

``--preset NAME`` builds ``rainbow.yml``'s ``NAME-SearchCoverage-v0`` section instead (its network,
batch, double Q and update rate) and scales to that section's own run (its ``n_timesteps``).

With ``--threads 2`` only the totals are kept (process CPU and wall time per env step): the
parts' thread clock would miss the second thread.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import torch as th
from _report import emit
from train_throughput import _assignment, build, default_config, section_overrides

from sb3_pointcloud.callbacks import WeightAverage

PER_STEP = ("env step", "peek labels", "masks", "acting forward", "replay add", "python")
PER_UPDATE = ("replay sample", "update forward", "update backward", "optimizer", "priorities", "weight average")


class RunningAverage(WeightAverage):
    """The default's weight average, timed as it runs, without its one save at a run's end (a
    save here would pickle the clock's wrappers, and through them the whole model)."""

    def _on_training_end(self) -> None:
        pass


class PartClock:
    """Exclusive thread-CPU time and calls per named part; a part called inside another is
    taken out of the outer one."""

    def __init__(self) -> None:
        self.time: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._stack: list[list[float]] = []  # per open part: [start, time of its inner parts]

    def wrap(self, obj, attr: str, part: str) -> None:
        fn = getattr(obj, attr)

        def timed(*args, **kwargs):
            self._stack.append([time.thread_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                start, inner = self._stack.pop()
                spent = time.thread_time() - start
                self.time[part] += spent - inner
                self.calls[part] += 1
                if self._stack:
                    self._stack[-1][1] += spent

        setattr(obj, attr, timed)


def default_run_calls(model, n_timesteps: int, starts: int) -> dict[str, float]:
    """Calls of each part in one default run of ``n_timesteps`` env steps: the updates after
    ``starts`` (the config's learning_starts) every ``train_freq`` steps, and the acting forwards
    (the steps that do not explore: epsilon falls linearly to its final value over
    ``exploration_fraction``)."""
    freq = model.train_freq.frequency
    updates = (n_timesteps - starts) // freq * model.gradient_steps
    eps0, eps1, frac = model.exploration_initial_eps, model.exploration_final_eps, model.exploration_fraction

    def eps(t: int) -> float:
        return 1.0 if t < starts else eps0 + (eps1 - eps0) * min(1.0, t / (frac * n_timesteps))

    forwards = sum(1.0 - eps(t) for t in range(n_timesteps))
    calls = {p: float(n_timesteps) for p in PER_STEP}
    calls["acting forward"] = forwards
    calls.update({p: float(updates) for p in PER_UPDATE})
    calls["target copy"] = float(n_timesteps // model.target_update_interval)
    return calls


def gemm_rate(n: int = 1024, repeats: int = 5) -> float:
    """fp32 GFLOP/s of an n^3 matrix product on this thread, the median of ``repeats``."""
    a, b = th.randn(n, n), th.randn(n, n)
    a @ b
    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        a @ b
        times.append(time.thread_time() - t0)
    return 2 * n**3 / statistics.median(times) / 1e9


def target_copy_time(model, repeats: int = 5) -> float:
    """Seconds of one target-net copy as DQN's ``_on_step`` makes it (SB3's ``polyak_update``)."""
    from stable_baselines3.common.utils import polyak_update

    times = []
    for _ in range(repeats):
        t0 = time.thread_time()
        polyak_update(model.q_net.parameters(), model.q_net_target.parameters(), model.tau)
        polyak_update(model.batch_norm_stats, model.batch_norm_stats_target, 1.0)
        times.append(time.thread_time() - t0)
    return statistics.median(times)


def update_flops(model) -> float:
    """FLOPs of one update (the losses' forwards and the backward) on a sampled batch."""
    from torch.utils.flop_counter import FlopCounterMode

    model.policy.set_training_mode(True)
    data = model.replay_buffer.sample(model.batch_size)
    with FlopCounterMode(display=False) as counter:
        with model._shared_neighbours():
            give = getattr(model.policy, "give_neighbours", None)  # absent before the kept neighbours
            if give is not None:
                give(data)
            per_sample, extras = model._losses(data)
        loss = (data.weights.view(-1) * per_sample).mean() + sum(extras.values())
        model.policy.optimizer.zero_grad()
        loss.backward()
    model.policy.optimizer.zero_grad()
    return float(counter.get_total_flops())


def run(args, section: dict) -> dict:
    """The timed run of ``section`` (the default's, or ``--preset``'s)."""
    overrides = section_overrides(section) if args.preset is not None else {}
    model = build(args.seed, args.warmup, {**overrides, **dict(args.set or [])})
    average = RunningAverage(decays=[0.998])
    model.learn(args.warmup + 1, callback=average)
    model.learn(200, reset_num_timesteps=False, callback=average)  # past the first updates' one-off costs
    clock = PartClock()
    buf, policy = model.replay_buffer, model.policy
    clock.wrap(model.env, "step", "env step")
    clock.wrap(model, "_peek_gains", "peek labels")
    clock.wrap(model, "_env_masks", "masks")
    clock.wrap(model, "_q_numpy", "acting forward")
    clock.wrap(buf, "add", "replay add")
    clock.wrap(buf, "sample", "replay sample")
    clock.wrap(model, "_losses", "update forward")
    clock.wrap(policy.optimizer, "step", "optimizer")
    clock.wrap(buf, "update_priorities", "priorities")
    clock.wrap(average, "_update", "weight average")
    backward, clip = th.Tensor.backward, th.nn.utils.clip_grad_norm_
    clock.wrap(th.Tensor, "backward", "update backward")
    clock.wrap(th.nn.utils, "clip_grad_norm_", "optimizer")
    try:
        wall0, cpu0, thread0 = time.perf_counter(), time.process_time(), time.thread_time()
        model.learn(args.steps, reset_num_timesteps=False, callback=average)
        wall, cpu, thread = time.perf_counter() - wall0, time.process_time() - cpu0, time.thread_time() - thread0
    finally:
        th.Tensor.backward, th.nn.utils.clip_grad_norm_ = backward, clip
    clock.time["python"] = thread - sum(clock.time.values())
    clock.calls["python"] = args.steps
    return {"clock": clock, "wall": wall, "cpu": cpu, "model": model}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="timed env steps after the warm-up")
    p.add_argument("--warmup", type=int, default=1000, help="steps before timing (learning starts there)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (the parts need 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--n-timesteps", type=int, default=None,
                   help="the run that the table scales to (default: the section's n_timesteps, 50,000)")
    p.add_argument("--preset", default=None, help="time rainbow.yml's <preset>-SearchCoverage-v0 section")
    p.add_argument("--set", action="append", default=None, metavar="NAME=VALUE",
                   type=_assignment, help="override an algorithm argument")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.preset is not None:
        from sb3_pointcloud.zoo import config_section

        try:
            section = config_section("rainbow", "SearchCoverage-v0", args.preset)
        except ValueError as err:
            p.error(f"--preset {args.preset!r}: {err}")
    else:
        section = default_config()
    if args.n_timesteps is None:
        args.n_timesteps = int(float(section["n_timesteps"]))
    for name in ("steps", "warmup", "threads", "n_timesteps"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    th.set_num_threads(args.threads)
    res = run(args, section)
    clock, model = res["clock"], res["model"]
    out = {"preset": args.preset, "threads": args.threads, "timed_env_steps": args.steps,
           "process_cpu_ms_per_env_step": round(1e3 * res["cpu"] / args.steps, 3),
           "wall_ms_per_env_step": round(1e3 * res["wall"] / args.steps, 3)}
    if args.threads == 1:
        calls = default_run_calls(model, args.n_timesteps, int(section["learning_starts"]))
        parts = {}
        for part in (*PER_STEP, *PER_UPDATE):
            n = clock.calls.get(part, 0)
            per_call = clock.time[part] / n if n else 0.0
            parts[part] = {"ms_per_call": round(1e3 * per_call, 3), "calls_in_a_run": round(calls[part]),
                           "cpu_min_in_a_run": round(per_call * calls[part] / 60, 2)}
        per_copy = target_copy_time(model)
        parts["target copy"] = {"ms_per_call": round(1e3 * per_copy, 3), "calls_in_a_run": round(calls["target copy"]),
                                "cpu_min_in_a_run": round(per_copy * calls["target copy"] / 60, 2)}
        out["parts"] = parts
        out["cpu_min_a_run"] = round(sum(v["cpu_min_in_a_run"] for v in parts.values()), 1)
        flops = update_flops(model)
        update_ms = sum(parts[p]["ms_per_call"] for p in ("update forward", "update backward"))
        out["update_gflop"] = round(flops / 1e9, 3)
        out["update_gflop_per_s"] = round(flops / update_ms / 1e6, 1)
        out["gemm_gflop_per_s"] = round(gemm_rate(), 1)
        out["update_ms_at_gemm_rate"] = round(flops / out["gemm_gflop_per_s"] / 1e6, 1)
        print("| part | ms a call | calls in a run | CPU-min |\n|---|---|---|---|")
        for part, v in parts.items():
            print(f"| {part} | {v['ms_per_call']} | {v['calls_in_a_run']:,} | {v['cpu_min_in_a_run']} |")
    emit(out, args.json)


if __name__ == "__main__":
    main()
