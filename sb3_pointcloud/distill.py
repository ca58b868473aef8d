"""Distil the seen-map planner back into the network, so that one forward pass plays like it.

``python -m sb3_pointcloud distill MODEL --out DIR`` (issue 44, section 3), DAgger (Ross et al.
2011) with a fixed teacher:

- The teacher is :class:`~sb3_pointcloud.planner.SeenPlanner` around a frozen copy of the model.
  It reads only the observations (the seen map), never the env's layout or ``peek``: the labels
  are fair, no simulator-only signal is used.
- Round 0 lets the teacher act; every later round lets the student (the network being trained,
  masked argmax) act, and the teacher labels the states that the student visits. The data of all
  rounds is kept (DAgger's aggregate).
- After each round the student takes ``updates`` Adam steps of a large-margin loss on its expected
  Q (Hester et al. 2018's DQfD margin, over the legal actions only): ``max_a [Q(s,a) + margin *
  (a != label)] - Q(s, label)``. It is zero once the label leads every other legal action by the
  margin, so states where the student already agrees change little; where the teacher falls back
  to the Q-argmax, the label is the frozen model's own choice.
- The layouts are ``reset(seed=seed..)``, by default from 20000, away from the protocol (0-99)
  and the layouts the planner was chosen on (1000-1029).
- Resumable: after each round, the student, the data and the history are written atomically
  under ``--out``; a rerun of the same command goes on from the last finished round.

The result is a plain model zip: ``evaluate --agents DIR/model.zip`` plays it alone, and with
``--plan`` it plans with its new Q at the leaves.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
from dataclasses import dataclass

import numpy as np
import torch as th

from .checks import check_number
from .evaluation import _points as episode_points
from .io import atomic_write
from .masks import env_masks
from .planner import DEFAULT_PLANNER, SeenPlanner, parse_rule

STATE_FILES = ("model.zip", "data.npz", "distill.json")


@dataclass(frozen=True)
class DistillConfig:
    """The knobs of :func:`distill`; the defaults were chosen with the shipped agent on layouts
    1000-1029 (docs/results.md, "Distilling the planner").

    :param rounds: DAgger rounds (round 0: the teacher acts)
    :param episodes: episodes collected per round
    :param steps: steps per episode
    :param updates: gradient steps after each round
    :param batch_size: states per gradient step, drawn uniformly from all rounds' data
    :param learning_rate: Adam's step size
    :param margin: the margin in points (the Q's unit) by which the label must lead
    :param anchor: the weight of ``mean_a legal (Q(s,a) - Q_teacher(s,a))^2``, which keeps the
        student's Q near the frozen model's where the margin asks nothing
    :param seed: the first layout (``reset(seed=seed + k)``)
    """

    rounds: int = 12
    episodes: int = 20
    steps: int = 100
    updates: int = 250
    batch_size: int = 64
    learning_rate: float = 1e-4
    margin: float = 1.0
    anchor: float = 0.1
    seed: int = 20_000

    def __post_init__(self) -> None:
        for name in ("rounds", "episodes", "steps", "updates", "batch_size"):
            check_number(name, getattr(self, name), 1, integer=True)
        check_number("learning_rate", self.learning_rate, 0.0, low_open=True)
        check_number("margin", self.margin, 0.0)
        check_number("anchor", self.anchor, 0.0)
        check_number("seed", self.seed, 0, integer=True)


def margin_loss(q: th.Tensor, labels: th.Tensor, masks: th.Tensor, margin: float) -> th.Tensor:
    """(B,) DQfD's large-margin loss over the legal actions.

    :param q: (B, A) Q-values
    :param labels: (B,) the teacher's actions (legal)
    :param masks: (B, A) bool, True = legal
    :param margin: what every other legal action is charged
    """
    rows = th.arange(q.shape[0], device=q.device)
    if not bool(masks[rows, labels].all()):
        raise ValueError("a label is an illegal action of its state")
    charged = q + margin * (th.arange(q.shape[1], device=q.device)[None, :] != labels[:, None])
    charged = charged.masked_fill(~masks, -th.inf)
    return charged.max(dim=1).values - q[rows, labels]


def collect(student, teacher: SeenPlanner, env, episodes: int, steps: int, seed: int, student_acts: bool,
            progress=None) -> dict[str, np.ndarray]:
    """Play ``episodes`` from ``reset(seed=seed..)``, the student or the teacher acting; the teacher
    labels every state.

    :return: ``obs`` (N, ...), ``masks`` (N, A), ``labels`` (N,), ``q_teacher`` (N, A) the
        teacher model's Q, ``agree`` (N,) whether the student's masked argmax is the label, and
        ``points`` / ``area`` per episode (the actor's)
    """
    obs_rows, mask_rows, labels, q_rows, agree, points, area = [], [], [], [], [], [], []
    for e in range(episodes):
        obs, info = env.reset(seed=seed + e)
        teacher.reset()
        curve = []
        for _ in range(steps):
            mask = env_masks(env)
            label = int(teacher.predict(obs, action_masks=mask)[0])
            mine = int(student.masked_argmax(obs[None], mask[None])[0])
            obs_rows.append(obs), mask_rows.append(mask), labels.append(label), q_rows.append(teacher.last_q)
            agree.append(mine == label)
            obs, _, terminated, truncated, info = env.step(mine if student_acts else label)
            curve.append(episode_points(info)[0])
            if progress is not None:
                progress.update(1)
            if terminated or truncated:
                break
        points.append(curve[-1])
        area.append(float(np.mean(curve)))
    return {"obs": np.stack(obs_rows), "masks": np.stack(mask_rows), "labels": np.array(labels, dtype=np.int64),
            "q_teacher": np.stack(q_rows).astype(np.float32), "agree": np.array(agree), "points": np.array(points, dtype=np.float64),
            "area": np.array(area, dtype=np.float64)}


def train_student(student, data: dict[str, np.ndarray], config: DistillConfig, optimizer, rng: np.random.Generator,
                  progress=None) -> float:
    """``config.updates`` gradient steps of :func:`margin_loss` plus the anchor on ``data``; the mean loss."""
    policy = student.policy
    policy.set_training_mode(True)
    n, losses = len(data["labels"]), []
    for _ in range(config.updates):
        idx = rng.integers(0, n, size=min(config.batch_size, n))
        obs_t, _ = policy.obs_to_tensor(data["obs"][idx])
        q = student.q_net(obs_t).float()
        masks = th.as_tensor(data["masks"][idx])
        loss = margin_loss(q, th.as_tensor(data["labels"][idx]), masks, config.margin).mean()
        if config.anchor > 0:
            drift = (q - th.as_tensor(data["q_teacher"][idx])) ** 2
            loss = loss + config.anchor * (drift * masks).sum() / masks.sum()
        optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(policy.parameters(), student.max_grad_norm)
        optimizer.step()
        losses.append(loss.item())
        if progress is not None:
            progress.update(1)
    policy.set_training_mode(False)
    return float(np.mean(losses))


def _merge(a: dict[str, np.ndarray] | None, b: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    keys = ("obs", "masks", "labels", "q_teacher")
    return {k: b[k] for k in keys} if a is None else {k: np.concatenate([a[k], b[k]]) for k in keys}


def _cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def distill(student, env, config: DistillConfig = DistillConfig(), rule: str = DEFAULT_PLANNER, out: str | None = None,
            teacher_model=None, progress: bool = True) -> list[dict]:
    """Train ``student`` (a loaded model of ours, changed in place) to act like the planner ``rule``
    around ``teacher_model`` (default: a frozen copy of the student as given).

    :param out: a folder for the state after each round (see the module's docstring); a run
        that finds it goes on from there, up to ``config.rounds`` (the rest of its config must be the same)
    :return: one dict per round: the data collected, the student's agreement with the teacher
        on it before training on it, the actor's points, the loss and the CPU seconds
    """
    from tqdm.auto import tqdm

    teacher = SeenPlanner(teacher_model if teacher_model is not None else copy.deepcopy(student), env, parse_rule(rule))
    history, data = [], None
    if out is not None and os.path.exists(os.path.join(out, "distill.json")):
        history, data = _resume(student, out, config, rule)
        if len(history) >= config.rounds:
            return history
    optimizer = th.optim.Adam(student.policy.parameters(), lr=config.learning_rate)
    if out is not None and history:
        optimizer.load_state_dict(th.load(os.path.join(out, "optimizer.pt"), weights_only=True))
    per_round = config.episodes * config.steps + config.updates
    with tqdm(total=config.rounds * per_round, initial=len(history) * per_round, unit="step",
              disable=not progress, desc="distil") as bar:
        for r in range(len(history), config.rounds):
            start = _cpu_seconds()
            rng = np.random.default_rng(config.seed + r)
            new = collect(student, teacher, env, config.episodes, config.steps,
                          config.seed + r * config.episodes, student_acts=r > 0, progress=bar)
            data = _merge(data, new)
            loss = train_student(student, data, config, optimizer, rng, progress=bar)
            history.append({"round": r, "actor": "student" if r > 0 else "teacher", "states": int(len(new["labels"])),
                            "total_states": int(len(data["labels"])), "agreement": float(new["agree"].mean()),
                            "actor_points": float(new["points"].mean()), "actor_area": float(new["area"].mean()),
                            "loss": loss, "cpu_s": round(_cpu_seconds() - start, 1)})
            bar.write(f"round {r}: {history[-1]['actor']} acted, agreement {history[-1]['agreement']:.3f}, "
                      f"points {history[-1]['actor_points']:.1f}, area {history[-1]['actor_area']:.1f}, loss {loss:.3f}")
            if out is not None:
                _save_state(student, optimizer, data, history, config, rule, out)
    return history


def _save_state(student, optimizer, data, history, config: DistillConfig, rule: str, out: str) -> None:
    os.makedirs(out, exist_ok=True)
    tmp = os.path.join(out, "model.tmp.zip")
    student.save(tmp)
    os.replace(tmp, os.path.join(out, "model.zip"))
    atomic_write(os.path.join(out, "optimizer.pt"), lambda fh: th.save(optimizer.state_dict(), fh), binary=True)
    atomic_write(os.path.join(out, "data.npz"), lambda fh: np.savez(fh, **data), binary=True)
    state = {"config": dataclasses.asdict(config), "rule": rule, "rounds": history}
    atomic_write(os.path.join(out, "distill.json"), lambda fh: json.dump(state, fh, indent=1))


def _resume(student, out: str, config: DistillConfig, rule: str):
    with open(os.path.join(out, "distill.json")) as fh:
        state = json.load(fh)
    mine = dataclasses.asdict(config)
    saved = {**mine, **state["config"], "rounds": 0}  # a field it predates: read as given now
    if saved != {**mine, "rounds": 0} or state["rule"] != rule:
        raise ValueError(f"{out!r} holds a distillation with other settings ({state['config']}, rule {state['rule']!r}); "
                         "give another --out, or the same settings (any --rounds) to go on with it")
    saved = type(student).load(os.path.join(out, "model.zip"), buffer_size=1, device="cpu")
    student.policy.load_state_dict(saved.policy.state_dict())
    with np.load(os.path.join(out, "data.npz")) as z:
        data = {k: z[k] for k in z.files}
    return state["rounds"], data


__all__ = ["DistillConfig", "collect", "distill", "margin_loss", "train_student"]
