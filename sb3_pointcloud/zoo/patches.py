"""Every change this project makes to rl_zoo3, in one place, applied only inside ``patched_zoo()``.

rl_zoo3 lets a package plug in little: its registries are plain dicts, and its experiment
manager builds its evaluation callbacks and calls ``model.learn`` itself. So, while our CLI
runs ``train`` / ``enjoy`` / ``record-video``:

- ``rl_zoo3.utils.ALGOS`` holds our algorithms (for ``enjoy`` / ``record-video``: the same
  classes with ``load`` defaulting to ``buffer_size=1``);
- ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER`` holds our Optuna samplers;
- ``rl_zoo3.exp_manager.EvalCallback`` / ``TrialEvalCallback`` are the masked ones of
  :mod:`sb3_pointcloud.callbacks` (unchanged behaviour for models that are not ours);
- ``rl_zoo3.exp_manager.ExperimentManager.learn`` keeps a resumed model's step count (``-i``):
  ``-n`` stays the run's total;
- ``ExperimentManager._preprocess_hyperparams`` gives the evaluation env the config's
  ``env_kwargs`` too: the zoo's own code gives them to the training env only, unless
  ``--env-kwargs`` is on the command line, so its evaluations ran another env (65-step
  episodes, no memory options) than the one trained on;
- for ``enjoy`` / ``record-video``, ``create_test_env`` (in ``rl_zoo3.utils`` and
  ``rl_zoo3.enjoy``) remembers the env it makes, so that our models play masked, as
  ``evaluate`` does: the policy that is deployed (``masked=False``: the unmasked argmax).

Each patched attribute is checked first; if a new rl_zoo3 moved one, :class:`ZooPatchError`
names it. On exit everything is put back as it was, so importing ``sb3_pointcloud`` changes
nothing in rl_zoo3.
"""

from __future__ import annotations

import importlib
from contextlib import contextmanager
from typing import Any

from ..masks import env_masks
from .registry import CONFIG_NAMES, SAMPLERS, ZOO_ALGOS

# (module, attribute path, what we need of it): the surface of rl_zoo3 that we touch.
PATCHED = (
    ("rl_zoo3.utils", "ALGOS", dict),
    ("rl_zoo3.hyperparams_opt", "HYPERPARAMS_SAMPLER", dict),
    ("rl_zoo3.exp_manager", "EvalCallback", type),
    ("rl_zoo3.exp_manager", "TrialEvalCallback", type),
    ("rl_zoo3.exp_manager", "ExperimentManager.learn", None),
    ("rl_zoo3.exp_manager", "ExperimentManager._preprocess_hyperparams", None),
)
PATCHED_FOR_PLAY = (
    ("rl_zoo3.utils", "create_test_env", None),
    ("rl_zoo3.enjoy", "create_test_env", None),
)


class PlayEnv:
    """The env that ``enjoy`` / ``record-video`` made: one per ``patched_zoo(inference=True)``,
    which yields it; the remembering ``create_test_env`` sets it and the inference classes read
    its masks (passed to both explicitly, no state on a class)."""

    def __init__(self, masked: bool = True, plan: str | None = None) -> None:
        self.env = None
        self.masked = masked
        self.plan = plan  # None: the network alone; "" or a name: that planner (planner.PLANNERS)
        self._planner = None

    def planner(self, model):
        """The seen-map planner around ``model`` on the play env's first env (built once)."""
        if self._planner is None:
            from ..planner import make_planner

            envs = getattr(self.env, "envs", None)
            if not envs:
                raise ValueError("--plan needs the play env in this process (a DummyVecEnv)")
            self._planner = make_planner(self.plan or None, model, envs[0])
        return self._planner

    def masks(self):
        """(n_envs, A) legal actions of the play env, or None (no env, unmasked play, or no masks)."""
        if self.env is None or not self.masked:
            return None
        try:
            return env_masks(self.env)
        except AttributeError:
            return None


class ZooPatchError(RuntimeError):
    """rl_zoo3 no longer has an attribute that this project patches."""


def _resolve(module: str, path: str) -> tuple[Any, str, Any]:
    """(owner object, attribute name, current value) of ``module.path``."""
    try:
        owner: Any = importlib.import_module(module)
    except ImportError as err:
        raise ZooPatchError(f"cannot import {module} ({err}); sb3-pointcloud's CLI needs rl_zoo3") from None
    *parents, name = path.split(".")
    for p in parents:
        owner = getattr(owner, p, None)
        if owner is None:
            break
    if owner is None or not hasattr(owner, name):
        import rl_zoo3

        raise ZooPatchError(
            f"rl_zoo3 {getattr(rl_zoo3, '__version__', '?')} has no {module}.{path}, which sb3-pointcloud patches "
            "(sb3_pointcloud/zoo/patches.py); it was written against rl_zoo3 2.7-2.9"
        )
    return owner, name, getattr(owner, name)


def check_zoo(play: bool = False) -> None:
    """Raise :class:`ZooPatchError` unless every patched rl_zoo3 attribute is where we expect it."""
    for module, path, kind in PATCHED + (PATCHED_FOR_PLAY if play else ()):
        _, _, value = _resolve(module, path)
        if kind is not None and not isinstance(value, kind):
            raise ZooPatchError(f"{module}.{path} is a {type(value).__name__}, expected a {kind.__name__}")


@contextmanager
def patched_zoo(inference: bool = False, masked: bool = True, plan: str | None = None):
    """rl_zoo3 with our algorithms, samplers, masked evaluation and resumable step count.

    :param inference: register the algorithms with ``load(buffer_size=1)`` and a masked
        ``predict`` (enjoy, videos)
    :param masked: with ``inference``, play with the play env's action masks
    :param plan: with ``inference``, play through this seen-map planner (None: the network alone)
    :return: (as the context's value) the :class:`PlayEnv` that enjoy / record-video fill
    """
    from ..callbacks import MaskedEvalCallback, MaskedTrialEvalCallback

    check_zoo(play=inference)
    play = PlayEnv(masked, plan)
    play_patches = []
    if inference:
        for module, path, _ in PATCHED_FOR_PLAY:
            owner, name, original = _resolve(module, path)
            play_patches.append((owner, name, original))
            setattr(owner, name, _remembering(original, play))
    algos = inference_classes(play) if inference else dict(ZOO_ALGOS)
    _, _, zoo_algos = _resolve("rl_zoo3.utils", "ALGOS")
    _, _, samplers = _resolve("rl_zoo3.hyperparams_opt", "HYPERPARAMS_SAMPLER")
    manager, _, zoo_learn = _resolve("rl_zoo3.exp_manager", "ExperimentManager.learn")
    _, _, zoo_preprocess = _resolve("rl_zoo3.exp_manager", "ExperimentManager._preprocess_hyperparams")
    exp_manager = importlib.import_module("rl_zoo3.exp_manager")
    saved_attrs = {"EvalCallback": exp_manager.EvalCallback, "TrialEvalCallback": exp_manager.TrialEvalCallback}
    saved_entries = [(d, {k: d[k] for k in new if k in d}, list(new)) for d, new in
                     ((zoo_algos, algos), (samplers, SAMPLERS))]
    zoo_algos.update(algos)
    samplers.update(SAMPLERS)
    exp_manager.EvalCallback = MaskedEvalCallback
    exp_manager.TrialEvalCallback = MaskedTrialEvalCallback
    names_before = {k: getattr(exp_manager, k) for k in CONFIG_NAMES if hasattr(exp_manager, k)}
    for name, value in CONFIG_NAMES.items():  # the zoo evals our YAML's strings in its module
        if name != "dict":
            setattr(exp_manager, name, value)
    manager.learn = _continuing_learn(zoo_learn)
    manager._preprocess_hyperparams = _eval_env_gets_config_kwargs(zoo_preprocess)
    try:
        yield play
    finally:
        for owner, name, original in play_patches:
            setattr(owner, name, original)
        play.env = None
        manager.learn = zoo_learn
        manager._preprocess_hyperparams = zoo_preprocess
        for name, value in saved_attrs.items():
            setattr(exp_manager, name, value)
        for name in CONFIG_NAMES:
            if name == "dict":
                continue
            if name in names_before:
                setattr(exp_manager, name, names_before[name])
            elif hasattr(exp_manager, name):
                delattr(exp_manager, name)
        for d, before, added in saved_entries:
            for k in added:
                d.pop(k, None)
            d.update(before)


def _eval_env_gets_config_kwargs(zoo_preprocess):
    """``_preprocess_hyperparams`` after which, with no ``--eval-env-kwargs`` given, the
    evaluation env uses the same ``env_kwargs`` as the training env (the config's included), and
    our callbacks with a ``run_folder`` get the run's folder (the zoo's ``save_path``)."""

    def preprocess(self, *args, **kwargs):
        out = zoo_preprocess(self, *args, **kwargs)
        if getattr(self, "_eval_env_kwargs_args", None) is None:
            self.eval_env_kwargs = self.env_kwargs
        for callback in out[2]:  # our callbacks that write into the run's folder are told it
            if hasattr(callback, "run_folder") and getattr(self, "save_path", None):
                callback.run_folder = self.save_path
        return out

    return preprocess


def _remembering(create_test_env, play: PlayEnv):
    """``create_test_env`` that remembers its env and, like the training run, builds it with the
    saved config's ``env_kwargs`` under the explicit ones (``record_video`` reads only
    ``args.yml``, so a model trained with memory options met an env without them)."""

    def make(env_id, *args, **kwargs):
        hyperparams = kwargs.get("hyperparams") or {}
        if "env_kwargs" in hyperparams:
            kwargs["env_kwargs"] = {**(hyperparams.pop("env_kwargs") or {}), **(kwargs.get("env_kwargs") or {})}
        play.env = create_test_env(env_id, *args, **kwargs)
        return play.env

    return make


class _Resumed:
    """The model, seen by the zoo's ``learn`` with ``reset_num_timesteps=False``.

    A proxy, so nothing is assigned on the model itself: an attribute set on a model is
    pickled with it at every save (a lambda there drags the Monitor's open file along).
    """

    def __init__(self, model) -> None:
        self._model = model

    def learn(self, total_timesteps, **kwargs):
        return self._model.learn(total_timesteps, reset_num_timesteps=False, **kwargs)

    def __getattr__(self, name):
        return getattr(self._model, name)


def _continuing_learn(zoo_learn):
    """``ExperimentManager.learn`` that, with ``-i``, keeps the loaded model's step count.

    The zoo's ``-i`` calls ``learn(n)`` with SB3's default ``reset_num_timesteps=True``, so a
    resumed run would start its ε schedule over at 1, wait ``learning_starts`` again and anneal
    PER's β from the start. Here a checkpoint at step s trains n - s more steps on the original
    schedules, as if it had never stopped.
    """

    def learn(self, model):
        done = int(getattr(model, "num_timesteps", 0))
        if not (self.continue_training and done > 0):
            return zoo_learn(self, model)
        total, remaining = self.n_timesteps, self.n_timesteps - done
        if remaining <= 0:
            print(f"Resumed at step {done:,}, which already reaches -n {total:,}: nothing to train")
            return None
        print(f"Resuming at step {done:,} of {total:,}: {remaining:,} steps to go")
        self.n_timesteps = remaining
        try:
            return zoo_learn(self, _Resumed(model))
        finally:
            self.n_timesteps = total

    return learn


def _small_buffer_load(cls: type, play: PlayEnv) -> type:
    class Inference(cls):
        @classmethod
        def load(klass, *args, **kwargs):
            kwargs.setdefault("buffer_size", 1)
            return super().load(*args, **kwargs)

        def predict(self, observation, state=None, episode_start=None, deterministic=False, action_masks=None):
            if action_masks is None:  # the zoo's enjoy / record_video pass none: the play env's
                action_masks = play.masks()
            if play.plan is not None:  # --plan: the seen-map planner decides, with the same masks
                return play.planner(self).predict(observation, state, episode_start, deterministic, action_masks)
            return super().predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    Inference.__name__, Inference.__qualname__ = cls.__name__, cls.__qualname__
    return Inference


def inference_classes(play: PlayEnv) -> dict[str, type]:
    """Our algorithms with ``load`` defaulting to ``buffer_size=1``, playing masked.

    ``rl_zoo3.enjoy`` / ``record_video`` pass ``buffer_size=1`` only to their own hard-coded
    off-policy list, so without this a loaded model would allocate its whole replay buffer; and
    they call ``predict`` without masks, so ``predict`` takes them from the play env
    (``play``, a :class:`PlayEnv`).
    """
    return {name: _small_buffer_load(cls, play) for name, cls in ZOO_ALGOS.items()}
