"""Rainbow as the paper ran it: C51 + dueling + double Q + n-step + PER + spectral norm.

Each component has a switch for ablations: ``double_q``, ``n_steps`` (1 = off),
``prioritized``, and ``policy_kwargs={"dueling": False, "spectral_norm": False}``. The defaults
are Hessel et al. 2018's, as the paper used them: Adam (lr 6.25e-5, eps 1.5e-4), n-step 3, PER
alpha 0.5 and beta 0.4 -> 1, gamma 0.99, batch 32, 51 atoms on [0, 415], a target update
every 8,000 steps. The ε schedule (1 -> 0 over 200k steps, learning from step 15k) lives in
the zoo configs.

One default differs from the masked DQNs: the illegal transitions of the side store are kept
out of the batches (``side_fraction=0``; pass ``replay_buffer_kwargs={"side_fraction": f}`` to
mix them in). Their targets are a point mass at the collision reward, and under C51's
cross-entropy a few per batch outweigh the rest: on the tiny test config the policy collapsed
to turning in place (the figures: docs/results.md, "Rainbow and the side store"). The masks
keep collisions out at run time, so nothing has to be learnt about them for the masked policy.

These switches reach past plain TD, all off by default:

- ``aux_gain_coef`` > 0 adds a gain head to the policy (``aux_gain=True``) and the loss
  ``aux_gain_coef * mean (head(s)_a - log(1 + g_a))^2`` over the labelled actions, from the
  same features as the Q head. ``aux_gain_labels="peek"``: g_a is the env's ``peek(a)`` for
  all six actions, asked at every rollout step (simulator-only labels, training only; 0 for
  an illegal action); ``"reward"``: the reward of the action taken, which every transition has.
  ``"seen"``: the twin's ``peek(a)`` of ``baselines.SeenScene``, the room holding only the
  objects the observation shows a point of (greedy-seen's gains: a function of what the agent
  sees, given the room); ``"seen2"``: for each first action a, the best two-step total
  ``max_b peek_path([a, b])`` on that twin (lookahead-2-seen's value of a). Both are
  simulator-only labels too (the simulator's ray caster on the known room), need a
  DummyVecEnv, and put a teacher the observation can follow behind the margin loss and
  ``explore_greedy``. ``aux_gain_peek_fraction`` < 1 asks ``peek`` at only that fraction of the rollout steps,
  drawn at random (a generator of its own, seeded from ``seed``); the other transitions carry
  no gain label. The six scans per step are a large part of a training step's cost on a CPU.
  The deployed policy acts on Q alone and sees only its observation either way.
- ``aux_margin_coef`` > 0 adds DQfD's large-margin loss (Hester et al. 2018) toward the
  peeked best action: on each transition with peek labels where some action gains anything,
  E = argmax_a g_a (every action that ties for the most) and the loss is ``aux_margin_coef *
  mean (max_a [Q(s, a) + m [a not in E]] - max_{a in E} Q(s, a)) / dz`` with ``m =
  aux_margin`` points, on the expected Q of the distributional head, in atoms (dz = the
  support's spacing, 8.3 points on [0, 415] with 51 atoms: C51's cross-entropy also counts in
  atoms, as DQfD's TD and margin terms both count in reward units; m = 5 is 0.6 atom there,
  near DQfD's 0.8). The teacher is the
  greedy oracle, only where it has something to take: states where nothing gains anything are
  left to TD. Needs peek labels (``aux_gain_labels="peek"``), with or without the gain head;
  simulator-only, training only. The rollouts stay the agent's own (no teacher episodes).
  ``aux_margin_fade_score`` fades the margin out once the agent has caught its teacher, as
  QDagger fades its distillation term: from the first evaluation (``MaskedEvalCallback``,
  which calls :meth:`Rainbow.on_evaluation`) whose mean return reaches that score (the
  teacher's mean return on such layouts, e.g. greedy's from ``evaluate --agents greedy``),
  the loss's weight falls linearly to 0 over ``aux_margin_fade_steps`` env steps, and stays
  there. The step it began is saved with the model, so a resumed run goes on fading.
  ``aux_margin_until`` = f in (0, 1] keeps the margin to the first share f of each episode: only
  rows whose observation shows less than f of the episode gone (the agent row's ``time_left``
  above 1 - f; it needs ``time_feature=True``) are taught, and TD alone learns the rest. The
  teacher early, TD late, within every episode, where the fade is over the training.
- ``explore_greedy`` = p > 0 puts the greedy oracle into exploration: at a share p of the
  exploratory steps (every step before ``learning_starts``, then the ε share) where the peek
  shows some gain, the proposal is the peeked best action (the lowest index of ties, as
  ``GreedyOracle``) instead of a uniform draw (a generator of its own, seeded from ``seed``).
  The replay holds the teacher's early play within the agent's own episodes, with no separate
  demonstration store; TD learns from it off-policy. Needs ``aux_gain_labels="peek"``;
  simulator-only, training only. Logged as ``rollout/teacher_share``.
- ``demo_steps`` = D > 0 puts a teacher's episodes into the replay, as DQfD's demonstrations
  (Hester et al. 2018): the first D env steps of training are played by ``demo_teacher``
  (``"lookahead-2-seen"`` by default; any oracle of ``baselines.make_baseline``: ``greedy``,
  ``lookahead-K`` and their ``-seen`` forms), built on each env of the DummyVecEnv and asked
  for every move (no ε, no Q). Those rows are marked in the buffer (``Samples.demo``) and stay
  there while the ring holds them (always, when ``buffer_size`` >= the run's steps). With
  ``aux_margin_coef`` > 0 the margin loss then teaches only the marked rows, toward the action
  the teacher took (DQfD's J_E on demonstration data), and only where the teacher saw something
  to gain (its ``last_value`` > 0); the agent's own rows are left to TD. ``aux_margin_until``
  still limits the rows. No priority bonus: PER ranks demonstrations like the rest.
  Simulator-only (the teacher asks the env or its seen twin), training only; logged as
  ``rollout/demo_moves``. Before D the updates (after ``learning_starts``) learn from the
  teacher's play alone.
- ``aux_gain_split=True`` (needs the gain head) splits Q into the first reward and the rest:
  the policy's Q is ``expm1(gain head) + E[Z]``, where the categorical head Z now learns the
  distribution of the return after the first reward, by TD on the target ``(R_n - r_t) +
  gamma^n (expm1(g'(s_{t+n}, a*)) + Z'(s_{t+n}, a*))`` (r_t: the taken action's label, the
  gain head's estimate where a row has none; g', Z': the target net's heads; a*: the argmax
  of the split Q). The one-step part of every action's value then comes from the gain head,
  which learns from labels of all six actions, and TD is left the part that needs the future.
  The deployed policy still reads only its observation (the gain head is part of it).
- Time limits as terminals: ``replay_buffer_kwargs={"handle_timeout_termination": False}``.
  Right when the time left is in the observation (``time_feature=True``), as Pardo et al.
  2018 show; without it, keep the default (bootstrap at a timeout).
"""

from __future__ import annotations

import re
from typing import Any, ClassVar

import numpy as np
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.vec_env import VecEnv

from search_coverage_envs.contract import ObsLayout, scale

from ..policies import C51CnnPolicy, C51MlpPolicy, C51MultiInputPolicy, C51Policy
from .masked import MaskedAlgorithm


def categorical_projection(next_probs: th.Tensor, rewards: th.Tensor, dones: th.Tensor, discounts: th.Tensor,
                           support: th.Tensor) -> th.Tensor:
    """Project r + (1 - done) * discount * z onto the fixed support (C51), vectorized.

    :param next_probs: (B, Z) target distribution at the next state
    :param rewards, dones, discounts: (B, 1)
    :param support: (Z,) atoms from v_min to v_max
    :return: (B, Z) projected distribution
    """
    if next_probs.dim() != 2 or next_probs.shape[1] != support.shape[0]:
        raise ValueError(f"next_probs must be (B, Z={support.shape[0]}), got {tuple(next_probs.shape)}")
    z = support.shape[0]
    v_min, v_max = float(support[0]), float(support[-1])
    dz = (v_max - v_min) / (z - 1)
    tz = (rewards + (1 - dones) * discounts * support[None, :]).clamp(v_min, v_max)  # (B, Z)
    b = (tz - v_min) / dz  # (B, Z) fractional atom index
    lo, hi = b.floor().long(), b.ceil().long()
    # Where b lands exactly on an atom, lo == hi and the whole mass goes there.
    w_lo = hi.float() - b + (lo == hi).float()
    w_hi = b - lo.float()
    m = th.zeros_like(next_probs)
    m.scatter_add_(1, lo, next_probs * w_lo)
    m.scatter_add_(1, hi, next_probs * w_hi)
    return m


def _grid_cell(env) -> float | None:
    """One grid cell in the observation's normalised units, from the env's ``grid_shape`` (a VecEnv's
    first env, or a gym env through its wrappers); None where the env says nothing of it."""
    try:
        shape = env.get_attr("grid_shape")[0] if isinstance(env, VecEnv) else env.get_wrapper_attr("grid_shape")
        return 1.0 / scale(tuple(shape))
    except (AttributeError, TypeError, ValueError):
        return None


GAIN_LABEL_SOURCES = ("peek", "reward", "seen", "seen2")
DEMO_TEACHER = re.compile(r"(greedy|lookahead-[1-4])(-seen)?")  # the oracles of baselines.make_baseline
SIX_LABELS = ("peek", "seen", "seen2")  # six labels a rollout step: a teacher's argmax to follow


class Rainbow(MaskedAlgorithm, DQN):
    """The paper's agent, with collision-free exploration (see :mod:`.masked`)."""

    policy_aliases: ClassVar[dict[str, Any]] = {
        "PointCloudPolicy": C51Policy, "MlpPolicy": C51MlpPolicy, "CnnPolicy": C51CnnPolicy,
        "MultiInputPolicy": C51MultiInputPolicy,
    }
    default_side_fraction = 0.0
    _policy_family = "it needs a categorical policy such as C51Policy"

    @classmethod
    def _accepts_policy(cls, policy_class: type) -> bool:
        return issubclass(policy_class, C51Policy)

    def __init__(self, policy, env, learning_rate=6.25e-5, buffer_size: int = 1_000_000,
                 learning_starts: int = 15_000, batch_size: int = 32, gamma: float = 0.99, train_freq=1,
                 target_update_interval: int = 8_000, exploration_initial_eps: float = 1.0,
                 exploration_final_eps: float = 0.0, max_grad_norm: float = 10.0, n_steps: int = 3,
                 prioritized: bool = True, double_q: bool = True, policy_kwargs: dict | None = None,
                 aux_gain_coef: float = 0.0, aux_gain_labels: str = "peek", aux_gain_peek_fraction: float = 1.0,
                 aux_margin_coef: float = 0.0, aux_margin: float = 5.0, aux_margin_fade_score: float | None = None,
                 aux_margin_fade_steps: int = 10_000, aux_margin_until: float | None = None,
                 explore_greedy: float = 0.0, aux_gain_split: bool = False, demo_steps: int = 0,
                 demo_teacher: str = "lookahead-2-seen", **kwargs) -> None:
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("optimizer_kwargs", {"eps": 1.5e-4})
        if isinstance(aux_gain_coef, bool) or not isinstance(aux_gain_coef, (int, float)) \
                or not np.isfinite(aux_gain_coef) or aux_gain_coef < 0:
            raise ValueError(f"aux_gain_coef must be a finite number >= 0, got {aux_gain_coef!r}")
        if aux_gain_labels not in GAIN_LABEL_SOURCES:
            raise ValueError(f"aux_gain_labels must be 'peek' or 'reward', got {aux_gain_labels!r} "
                             "('seen' and 'seen2', the seen twin's labels, are the other two)")
        if isinstance(aux_gain_peek_fraction, bool) or not isinstance(aux_gain_peek_fraction, (int, float)) \
                or not 0 < aux_gain_peek_fraction <= 1:
            raise ValueError(f"aux_gain_peek_fraction must be a number in (0, 1], got {aux_gain_peek_fraction!r}")
        for name, value in (("aux_margin_coef", aux_margin_coef), ("aux_margin", aux_margin)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if aux_margin_fade_score is not None and (isinstance(aux_margin_fade_score, bool) or not isinstance(
                aux_margin_fade_score, (int, float)) or not np.isfinite(aux_margin_fade_score)):
            raise ValueError(f"aux_margin_fade_score must be a finite number or None, got {aux_margin_fade_score!r}")
        if isinstance(aux_margin_fade_steps, bool) or not isinstance(aux_margin_fade_steps, (int, np.integer)) \
                or aux_margin_fade_steps < 1:
            raise ValueError(f"aux_margin_fade_steps must be an integer >= 1, got {aux_margin_fade_steps!r}")
        if aux_margin_fade_score is not None and not aux_margin_coef > 0:
            raise ValueError(f"aux_margin_fade_score={aux_margin_fade_score!r} fades the margin loss, which is off: "
                             f"set aux_margin_coef > 0")
        if aux_margin_until is not None and (isinstance(aux_margin_until, bool) or not isinstance(
                aux_margin_until, (int, float)) or not 0 < aux_margin_until <= 1):
            raise ValueError(f"aux_margin_until must be a share of the episode in (0, 1] or None, got {aux_margin_until!r}")
        if aux_margin_until is not None and not aux_margin_coef > 0:
            raise ValueError(f"aux_margin_until={aux_margin_until!r} limits the margin loss, which is off: "
                             f"set aux_margin_coef > 0")
        if isinstance(explore_greedy, bool) or not isinstance(explore_greedy, (int, float)) \
                or not 0 <= explore_greedy <= 1:
            raise ValueError(f"explore_greedy must be a number in [0, 1], got {explore_greedy!r}")
        if explore_greedy > 0 and aux_gain_labels == "reward":
            raise ValueError(f"explore_greedy > 0 needs aux_gain_labels='peek' (or 'seen' / 'seen2': six labels a "
                             f"step, the teacher's action their argmax), got aux_gain_labels={aux_gain_labels!r}")
        if isinstance(demo_steps, bool) or not isinstance(demo_steps, (int, np.integer)) or demo_steps < 0:
            raise ValueError(f"demo_steps must be an integer >= 0, got {demo_steps!r}")
        if not isinstance(demo_teacher, str) or not DEMO_TEACHER.fullmatch(demo_teacher):
            raise ValueError(f"demo_teacher must name an oracle baseline: 'greedy', 'lookahead-K' (K in 1-4) or their "
                             f"'-seen' forms, got {demo_teacher!r}")
        if aux_margin_coef > 0 and aux_gain_labels == "reward" and not demo_steps:
            raise ValueError(f"aux_margin_coef > 0 needs aux_gain_labels='peek' (or 'seen' / 'seen2': six labels a "
                             f"step, the teacher's action their argmax), got aux_gain_labels={aux_gain_labels!r}")
        if not isinstance(aux_gain_split, bool):
            raise ValueError(f"aux_gain_split must be True or False, got {aux_gain_split!r}")
        if aux_gain_split and not aux_gain_coef > 0:
            raise ValueError("aux_gain_split=True splits Q into the gain head's first reward and the rest: it needs "
                             f"the gain head (aux_gain_coef > 0), got aux_gain_coef={aux_gain_coef!r}")
        if aux_gain_split and aux_gain_labels == "seen2":
            raise ValueError("aux_gain_split=True reads the gain head as the first reward; aux_gain_labels='seen2' "
                             "labels two steps")
        if aux_gain_split and aux_margin_coef > 0:
            raise ValueError("aux_gain_split=True with aux_margin_coef > 0 is not supported: the margin loss reads "
                             "the categorical head's expectation alone")
        self.aux_gain_coef, self.aux_gain_labels = float(aux_gain_coef), aux_gain_labels
        self.aux_gain_peek_fraction = float(aux_gain_peek_fraction)
        self.aux_margin_coef, self.aux_margin = float(aux_margin_coef), float(aux_margin)
        self.aux_margin_fade_score = None if aux_margin_fade_score is None else float(aux_margin_fade_score)
        self.aux_margin_fade_steps = int(aux_margin_fade_steps)
        self.aux_margin_until = None if aux_margin_until is None else float(aux_margin_until)
        self.explore_greedy = float(explore_greedy)
        self.demo_steps, self.demo_teacher = int(demo_steps), demo_teacher
        self.margin_fade_start: int | None = None  # the env step the fade began (saved with the model)
        if self.aux_gain_coef > 0:
            policy_kwargs["aux_gain"] = True
        if aux_gain_split:
            policy_kwargs["gain_split"] = True
        if policy_kwargs.get("gain_reader") == "pose" and policy_kwargs.get("gain_pose_cell") is None:
            cell = _grid_cell(env)
            if cell is None:
                raise ValueError("gain_reader='pose' needs gain_pose_cell (one grid cell in the observation's units, "
                                 f"1 / half the grid's longer side), and the env {env!r} has no grid_shape to take it from")
            policy_kwargs["gain_pose_cell"] = cell
        if self.aux_gain_coef > 0 or self.aux_margin_coef > 0:
            stored = "reward" if aux_gain_labels == "reward" else "peek"  # the buffer: one label or six a step
            kwargs["replay_buffer_kwargs"] = {**(kwargs.get("replay_buffer_kwargs") or {}), "gain_labels": stored}
        super().__init__(policy, env, learning_rate=learning_rate, buffer_size=buffer_size,
                         learning_starts=learning_starts, batch_size=batch_size, gamma=gamma, train_freq=train_freq,
                         target_update_interval=target_update_interval,
                         exploration_initial_eps=exploration_initial_eps, exploration_final_eps=exploration_final_eps,
                         max_grad_norm=max_grad_norm, n_steps=n_steps, prioritized=prioritized, double_q=double_q,
                         policy_kwargs=policy_kwargs, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if not hasattr(self.q_net, "logits"):
            raise ValueError(f"Rainbow needs a categorical policy such as C51Policy, got {type(self.policy).__name__}")
        if getattr(self, "aux_margin_until", None) is not None:
            try:
                layout = ObsLayout.of_space(self.observation_space)
            except (TypeError, ValueError, AttributeError):
                layout = None
            if layout is None or not layout.time_feature:
                raise ValueError(f"aux_margin_until={self.aux_margin_until!r} reads the time left from the observation: "
                                 "it needs the env's time_feature=True (a point-cloud observation with time_left), "
                                 f"got the observation space {self.observation_space}")
            self._time_left_channel = layout.index("time_left")  # resolved once, read at every update

    def _q_values(self, obs: th.Tensor) -> th.Tensor:
        return self.policy.q_net(obs)

    @property
    def has_gain_head(self) -> bool:
        return getattr(self.q_net, "gain_head", None) is not None

    def predict_gains(self, observation) -> np.ndarray:
        """The gain head's prediction of the points each action would bring, (B, A) float32
        (B = 1 for one observation): expm1 of the head, whose target is log(1 + gain). It reads
        only the observation; a test-time rule may act on it (evaluation.GainFirst)."""
        if not self.has_gain_head:
            raise ValueError("this model has no gain head: train it with aux_gain_coef > 0")
        self.policy.set_training_mode(False)
        obs_t, _ = self.policy.obs_to_tensor(self._as_space_dtype(observation))
        with th.inference_mode():
            _, head = self.q_net.logits_and_gains(obs_t)
        return np.expm1(head.float().cpu().numpy())

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_peek_rng", "_teacher_rng", "_step_gains", "_seen_scenes",
                "_demo_teachers"]

    def _sample_action(self, learning_starts: int, action_noise=None, n_envs: int = 1):
        self._step_gains = None
        # The teacher needs the peeks only while some step can explore (a model saved before the
        # switch has no explore_greedy).
        teacher = getattr(self, "explore_greedy", 0.0) > 0 and (
            self.num_timesteps < learning_starts or self.exploration_rate > 0)
        if (self._uses_peek or teacher) and self._peek_now():
            gains = self._peek_gains()
            if self._uses_peek:
                self.replay_buffer.stage_gains(gains)
            self._step_gains = gains
        if self.num_timesteps < getattr(self, "demo_steps", 0):  # a model saved before the switch has none
            actions, flags = self._demo_actions()
            self.replay_buffer.stage_demo(flags)
            self._n_demo = getattr(self, "_n_demo", 0) + len(actions)
            return actions, actions
        return super()._sample_action(learning_starts, action_noise, n_envs)

    def _dummy_envs(self, purpose: str) -> list:
        """The envs of the training DummyVecEnv (under any VecEnv wrappers), for what acts in this process."""
        venv = self.env
        while not hasattr(venv, "envs") and hasattr(venv, "venv"):
            venv = venv.venv
        if not hasattr(venv, "envs"):
            raise TypeError(f"{purpose} keeps a twin of each env in this process: it needs a DummyVecEnv, "
                            f"got {type(venv).__name__}")
        return venv.envs

    def _demo_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """The teacher's move in each env (n_envs,), and whether it saw anything to gain (n_envs,) bool."""
        teachers = getattr(self, "_demo_teachers", None)
        if teachers is None:  # built lazily, and again after a load: the teachers are not saved
            from ..baselines import make_baseline

            teachers = self._demo_teachers = [make_baseline(self.demo_teacher, e)
                                              for e in self._dummy_envs(f"demo_teacher={self.demo_teacher!r}")]
        actions = np.array([t.act(obs) for t, obs in zip(teachers, self._last_obs)], dtype=np.int64)
        flags = np.array([(t.last_value or 0.0) > 0 for t in teachers], dtype=bool)
        return actions, flags

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        teachers = getattr(self, "_demo_teachers", None)
        if teachers is not None:
            for teacher, done in zip(teachers, dones):
                if done:  # a new episode: forget the last one's memory (the seen twin)
                    teacher.reset()

    def _explore_proposal(self, n_envs: int) -> np.ndarray:
        """A random action, or, at a share ``explore_greedy`` of the exploratory steps whose peek
        shows some gain, the peeked best action (the greedy oracle's: the lowest index of ties)."""
        proposal = super()._explore_proposal(n_envs)
        gains = getattr(self, "_step_gains", None)
        if getattr(self, "explore_greedy", 0.0) <= 0 or gains is None:
            return proposal
        if getattr(self, "_teacher_rng", None) is None:  # also after a load: the generator is not saved
            self._teacher_rng = np.random.default_rng(None if self.seed is None else (self.seed, 29))
        teach = (self._teacher_rng.random(n_envs) < self.explore_greedy) & (gains.max(axis=1) > 0)
        self._n_teacher = getattr(self, "_n_teacher", 0) + int(teach.sum())
        return np.where(teach, gains.argmax(axis=1), proposal)

    @property
    def _uses_peek(self) -> bool:
        """Whether rollout steps ask the env's ``peek`` for labels (the gain head or the margin loss)."""
        label_margin = self.margin_weight > 0 and not getattr(self, "demo_steps", 0)  # demos: the taken action
        return self.aux_gain_labels in SIX_LABELS and (self.aux_gain_coef > 0 or label_margin)

    def _peek_now(self) -> bool:
        """Whether this rollout step gets peek labels (always at a fraction of 1, drawing nothing)."""
        if self.aux_gain_peek_fraction >= 1:
            return True
        if getattr(self, "_peek_rng", None) is None:  # also after a load: the generator is not saved
            self._peek_rng = np.random.default_rng(None if self.seed is None else (self.seed, 23))
        return bool(self._peek_rng.random() < self.aux_gain_peek_fraction)

    def _peek_gains(self) -> np.ndarray:
        """(n_envs, A): the reward each action would bring now (the env's ``peek``; with 'seen' /
        'seen2' labels, the seen twin's one- or two-step value), 0 where illegal."""
        if not self.env.has_attr("peek"):
            raise TypeError(f"aux_gain_labels={self.aux_gain_labels!r} needs an env with peek(action) "
                            "(SearchCoverageEnv); use aux_gain_labels='reward' for others")
        n_act = int(self.action_space.n)
        if self.aux_gain_labels in ("seen", "seen2"):
            gains = np.array([self._seen_values(k, obs) for k, obs in enumerate(self._last_obs)], dtype=np.float64)
        else:
            gains = np.stack([self.env.env_method("peek", a) for a in range(n_act)], axis=1)
        return np.where(self._env_masks(), gains, 0.0).astype(np.float32)

    def _seen_values(self, index: int, obs: np.ndarray) -> list[float]:
        """The six labels of env ``index`` from its ``SeenScene`` twin (kept in step with its obs)."""
        scenes = getattr(self, "_seen_scenes", None)
        if scenes is None:  # built lazily, and again after a load: the twins are not saved
            from ..baselines import SeenScene

            scenes = self._seen_scenes = [SeenScene(e) for e in self._dummy_envs(
                f"aux_gain_labels={self.aux_gain_labels!r}")]
        twin = scenes[index].sync(obs)
        n_act = int(self.action_space.n)
        if self.aux_gain_labels == "seen":
            return [twin.peek(a) for a in range(n_act)]
        return [max(twin.peek_path([a, b]) for b in range(n_act)) for a in range(n_act)]

    def on_evaluation(self, mean_reward: float) -> None:
        """Told each evaluation's mean return (by ``MaskedEvalCallback``): the first that reaches
        ``aux_margin_fade_score`` starts the margin's fade. A no-op without a fade score."""
        if getattr(self, "aux_margin_fade_score", None) is None or self.margin_fade_start is not None:
            return
        if mean_reward >= self.aux_margin_fade_score:
            self.margin_fade_start = int(self.num_timesteps)
            if self.verbose:
                print(f"the margin loss fades from step {self.num_timesteps}: an evaluation scored {mean_reward:.1f} "
                      f">= the teacher's {self.aux_margin_fade_score:.1f}")

    @property
    def margin_weight(self) -> float:
        """The margin loss's weight now: ``aux_margin_coef``, times the fade's share left (1 before it)."""
        coef = getattr(self, "aux_margin_coef", 0.0)  # a model saved before the switch has none
        start = getattr(self, "margin_fade_start", None)
        if start is None:
            return coef
        return coef * max(0.0, 1.0 - (self.num_timesteps - start) / self.aux_margin_fade_steps)

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        super().train(gradient_steps, batch_size)
        if getattr(self, "aux_margin_fade_score", None) is not None:
            self.logger.record("train/aux_margin_weight", self.margin_weight)
        if getattr(self, "demo_steps", 0):
            self.logger.record("rollout/demo_moves", getattr(self, "_n_demo", 0))
        if getattr(self, "explore_greedy", 0.0) > 0 and self._n_proposals:
            self.logger.record("rollout/teacher_share", getattr(self, "_n_teacher", 0) / self._n_proposals)

    def _losses(self, data) -> tuple[th.Tensor, dict[str, th.Tensor]]:
        margin_coef = self.margin_weight
        split = self._gain_split
        if not split and ((self.aux_gain_coef <= 0 and margin_coef <= 0) or data.gains is None):
            return self._per_sample_loss(data), {}
        # The target first: its training-mode forward of the online net steps spectral norm's
        # power iteration in place, which must come before the forward that backpropagates.
        next_probs, rewards = self._target_parts(data)
        extras = {}
        if self.aux_gain_coef > 0 or split:
            logits, pred = self.q_net.logits_and_gains(data.observations)  # (B, A, Z), (B, A)
        else:
            logits = self.q_net.logits(data.observations)
        if self.aux_gain_coef > 0 and data.gains is not None:
            known = ~th.isnan(data.gains)
            target = th.log1p(data.gains.nan_to_num(0.0).clamp(min=0.0))
            aux = (((pred.float() - target) ** 2) * known).sum() / known.sum().clamp(min=1)
            extras["aux_gain_loss"] = self.aux_gain_coef * aux
        if split:
            # The categorical head learns the return after the first reward: take that reward out
            # of the n-step return (its label; the gain head's own estimate where a row has none,
            # as with aux_gain_peek_fraction < 1).
            rows = th.arange(logits.shape[0], device=logits.device)
            taken = data.actions.view(-1).long()
            estimate = th.expm1(pred.detach().float()[rows, taken])
            first = estimate if data.gains is None else th.where(th.isnan(data.gains[rows, taken]), estimate,
                                                                  data.gains[rows, taken])
            rewards = rewards - first.view_as(rewards)
        if margin_coef > 0 and getattr(self, "demo_steps", 0):
            extras["aux_margin_loss"] = margin_coef * self._demo_margin_loss(logits, data)
        elif margin_coef > 0:
            extras["aux_margin_loss"] = margin_coef * self._margin_loss(logits, data.gains,
                                                                        self._margin_rows(data.observations))
        target_probs = categorical_projection(next_probs, rewards, data.dones, data.discounts, self.q_net.support)
        return self._cross_entropy(target_probs, logits, data), extras

    def _margin_rows(self, observations: th.Tensor) -> th.Tensor | None:
        """(B,) bool: the rows the margin may teach under ``aux_margin_until`` (those less than that
        share into their episode, by the agent row's ``time_left``); None: every row."""
        until = getattr(self, "aux_margin_until", None)  # a model saved before the switch has none
        if until is None:
            return None
        elapsed = 1.0 - observations[:, 0, self._time_left_channel].float()
        return elapsed + 1e-5 < until  # the tolerance: time_left = 1 - t / T is rounded to float32

    def _margin_loss(self, logits: th.Tensor, gains: th.Tensor, rows: th.Tensor | None = None) -> th.Tensor:
        """DQfD's large-margin loss toward the peeked best action, over the rows where some action
        gains anything, in atoms of the support (0 with no such row).

        :param logits: (B, A, Z) the online net's
        :param gains: (B, A) the peek labels, NaN in an unlabelled row
        :param rows: (B,) bool, the rows it may teach (``aux_margin_until``); None: all
        """
        labelled = ~th.isnan(gains).any(dim=1)
        g = gains.nan_to_num(0.0)
        best_gain = g.amax(dim=1, keepdim=True)
        teach = labelled & (best_gain.squeeze(1) > 0)  # (B,)
        if rows is not None:
            teach = teach & rows
        best = g >= best_gain  # (B, A): every action that ties for the most is the teacher's
        return self._large_margin(logits, best, teach)

    def _demo_margin_loss(self, logits: th.Tensor, data) -> th.Tensor:
        """DQfD's J_E on the demonstration rows (``Samples.demo``): toward the action the teacher
        took, within ``aux_margin_until``'s rows (0 with no such row in the batch)."""
        if data.demo is None:
            return logits.new_zeros(())
        teach = data.demo.to(logits.device)
        rows = self._margin_rows(data.observations)
        if rows is not None:
            teach = teach & rows
        taken = data.actions.view(-1).long()
        best = th.nn.functional.one_hot(taken, logits.shape[1]).bool()  # (B, A)
        return self._large_margin(logits, best, teach)

    def _large_margin(self, logits: th.Tensor, best: th.Tensor, teach: th.Tensor) -> th.Tensor:
        """mean over the ``teach`` rows of max_a [Q(s, a) + m [a not in best]] - max_{a in best} Q(s, a),
        in atoms of the support; ``best`` (B, A) bool marks the teacher's actions."""
        support = self.q_net.support
        q = (logits.float().softmax(-1) * support).sum(-1)  # (B, A) expected Q
        margins = th.where(best, 0.0, self.aux_margin)
        excess = (q + margins).amax(dim=1) - q.masked_fill(~best, -th.inf).amax(dim=1)  # (B,) >= 0
        dz = float(support[-1] - support[0]) / (support.shape[0] - 1)
        return (excess * teach).sum() / teach.sum().clamp(min=1) / dz

    def _per_sample_loss(self, data) -> th.Tensor:
        target_probs = self._target_probs(data)
        return self._cross_entropy(target_probs, self.q_net.logits(data.observations), data)

    def _target_probs(self, data) -> th.Tensor:
        """The projected target distribution (B, Z) of the taken actions."""
        next_probs, rewards = self._target_parts(data)
        return categorical_projection(next_probs, rewards, data.dones, data.discounts, self.q_net.support)

    @property
    def _gain_split(self) -> bool:
        return bool(getattr(self.q_net, "gain_split", False))

    def _target_parts(self, data) -> tuple[th.Tensor, th.Tensor]:
        """The target net's distribution (B, Z) at the bootstrap state for the chosen next action,
        and the n-step return (B, 1) it is shifted by. With ``gain_split`` the shift also holds
        the discounted first reward of the bootstrap state (the target's gain head at the next
        action), since the distribution there is of the return after it."""
        b = data.actions.shape[0]
        support = self.q_net.support
        split = self._gain_split
        with th.no_grad(), self._shared_neighbours():
            if split:
                next_logits, next_gains = self.q_net_target.logits_and_gains(data.next_observations)
            else:
                next_logits = self.q_net_target.logits(data.next_observations)
            next_probs = next_logits.float().softmax(-1)  # (B, A, Z)
            if self.double_q:
                next_q = self.q_net(data.next_observations)  # (B, A)
            else:
                next_q = (next_probs * support).sum(-1)
                if split:
                    next_q = next_q + th.expm1(next_gains.float())
            next_a = self._legal_next(next_q, data).argmax(dim=1)  # (B,) expected Q masked, not logits
            rows = th.arange(b, device=next_a.device)
            rewards = data.rewards
            if split:
                first = th.expm1(next_gains.float()[rows, next_a]).view_as(rewards)
                rewards = rewards + (1 - data.dones) * data.discounts * first
            return next_probs[rows, next_a], rewards

    @staticmethod
    def _cross_entropy(target_probs: th.Tensor, logits: th.Tensor, data) -> th.Tensor:
        """(B,) cross-entropy of the taken actions' predicted distributions, also the PER priority."""
        logits = logits.float()  # (B, A, Z)
        b = logits.shape[0]
        log_p = logits[th.arange(b, device=logits.device), data.actions.view(-1).long()].log_softmax(-1)  # (B, Z)
        return -(target_probs * log_p).sum(-1)
