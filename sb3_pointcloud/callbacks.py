"""ResumableCheckpoint: the model and its replay buffer, saved together and atomically.

The zoo's ``--save-freq`` saves models only, and its ``-i`` looks for ``replay_buffer.pkl``
beside the model. This callback writes ``<log dir>/checkpoint/<name>.zip`` and
``<log dir>/checkpoint/replay_buffer.pkl`` every ``save_freq`` steps, as one pair: both are
written to a new folder, and ``checkpoint`` (a symlink) is switched to it in one rename, so a
run killed at any moment, or a full disk, leaves the previous complete pair. It
saves at the start of the rollout after ``save_freq`` steps, when the model's step count and
its replay buffer agree:

    python -m sb3_pointcloud train ... -i logs/rainbow/SearchCoverage-v0_1/checkpoint/model.zip

MaskedEvalCallback / MaskedTrialEvalCallback: the zoo's evaluation callbacks, with masks.

WeightAverage: exponential moving averages of the policy's weights over the gradient updates
(Polyak averaging), saved beside the final model as other models to deploy; training is untouched.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import time

import torch as th
from rl_zoo3.callbacks import TrialEvalCallback
from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback
from stable_baselines3.common.callbacks import BaseCallback

from .io import atomic_write
from .masks import is_masking_supported


def _run_folder(callback: BaseCallback) -> str:
    """The run's folder: the one the zoo names (``callback.run_folder``, set by ``patched_zoo``),
    else where a Monitor in this process writes ``0.monitor.csv``, else the logger's. The
    Monitor is read in this process only: a SubprocVecEnv cannot send its open file back."""
    named = getattr(callback, "run_folder", None)
    if named:
        return named
    venv = callback.training_env
    while not hasattr(venv, "envs") and hasattr(venv, "venv"):  # VecEnv wrappers
        venv = venv.venv
    for env in getattr(venv, "envs", [])[:1]:
        while env is not None:
            writer = getattr(env, "results_writer", None)
            if writer is not None:
                return os.path.dirname(writer.file_handler.name)
            env = getattr(env, "env", None)
    return callback.model.logger.get_dir() or "."


class ResumableCheckpoint(BaseCallback):
    """:param save_freq: env steps between checkpoints (per env: divided by n_envs)
    :param name: the model file's stem (the zoo's ``-i`` wants ``<dir>/<name>.zip``)
    :param save_path: where to write; default: ``checkpoint/`` in the run's folder (where the
        Monitor writes), else in the logger's folder
    """

    def __init__(self, save_freq: int, name: str = "model", save_path: str | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1, got {save_freq}")
        self.save_freq, self.name, self.save_path = save_freq, name, save_path
        self.run_folder: str | None = None  # the zoo's run folder, when the zoo runs it

    def _folder(self) -> str:
        return self.save_path or os.path.join(_run_folder(self), "checkpoint")

    def _init_callback(self) -> None:
        self._due = False
        if self.save_path is None:
            self._remove_stale_siblings()

    STALE_AGE_S = 900  # a save in progress (another run writing its pair) is never this old

    def _remove_stale_siblings(self) -> None:
        """A kill during a save leaves ``checkpoint-*.tmp`` behind, and a resumed zoo run trains in a
        new run folder (``<env>_2``): remove the stale ones in every run folder of this log root."""
        try:
            folder = os.path.abspath(self._folder())
        except Exception:  # noqa: BLE001 - no run folder to tell: nothing to clean
            return
        run = os.path.dirname(folder)
        stem = os.path.basename(run).rsplit("_", 1)[0]
        pattern = os.path.join(glob.escape(os.path.dirname(run)), glob.escape(stem) + "_*",
                               glob.escape(os.path.basename(folder)) + "-*.tmp")
        now = time.time()
        for stale in glob.glob(pattern):
            try:
                if now - os.path.getmtime(stale) > self.STALE_AGE_S:
                    shutil.rmtree(stale, ignore_errors=True)
            except OSError:
                continue

    def _on_step(self) -> bool:
        if self.n_calls % max(self.save_freq // self.training_env.num_envs, 1) == 0:
            self._due = True
        return True

    def _on_rollout_start(self) -> None:
        # Here every step taken is also in the replay buffer (during _on_step the current
        # transition is not stored yet), so model and buffer agree.
        if self._due:
            self._due = False
            self.save()

    def save(self) -> str:
        """Write the model and its replay buffer as one pair, and swap the pair in atomically.

        Both go to a new folder ``checkpoint-<steps>-<ns>/``; then the symlink ``checkpoint`` is
        pointed at it with one rename, and the previous folder is removed. A crash or a full disk
        at any moment leaves ``checkpoint/`` holding the previous complete pair.
        """
        link = os.path.normpath(self._folder())
        parent = os.path.dirname(os.path.abspath(link))
        os.makedirs(parent, exist_ok=True)
        if os.path.isdir(link) and not os.path.islink(link):  # an older plain folder: migrate it
            os.replace(link, f"{link}-legacy")
            os.symlink(os.path.basename(link) + "-legacy", link)
        target = f"{link}-{self.num_timesteps}-{time.time_ns()}"  # never the folder in use
        tmp = f"{target}.tmp"
        for stale in glob.glob(f"{glob.escape(link)}-*.tmp"):  # left by a kill during an earlier save
            shutil.rmtree(stale, ignore_errors=True)
        os.makedirs(tmp)
        try:
            self.model.save(os.path.join(tmp, f"{self.name}.zip"))
            if getattr(self.model, "replay_buffer", None) is not None:
                self.model.save_replay_buffer(os.path.join(tmp, "replay_buffer.pkl"))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)  # the previous pair stays in place
            raise
        os.replace(tmp, target)
        previous = os.path.realpath(link) if os.path.islink(link) else None
        new_link = f"{link}.tmp-link"
        if os.path.lexists(new_link):
            os.remove(new_link)
        os.symlink(os.path.basename(target), new_link)
        os.replace(new_link, link)  # the one atomic step
        if previous and os.path.realpath(previous) != os.path.realpath(target):
            shutil.rmtree(previous, ignore_errors=True)
        model_path = os.path.join(link, f"{self.name}.zip")
        if self.verbose:
            print(f"checkpoint at {self.num_timesteps} steps: {model_path}")
        return model_path


class MaskedEvalCallback(MaskableEvalCallback):
    """SB3's ``EvalCallback`` that passes the eval env's ``action_masks()`` to ``predict``.

    The zoo evaluates with ``predict(obs)`` alone, so under the collision-free wrapper's
    ``collide`` mode a proposed collision ends the eval episode, and ``best_model.zip`` is
    picked by how rarely the unmasked argmax collides, not by the masked policy that is
    deployed. This callback masks whenever the model is one of ours and the eval env exposes
    ``action_masks()``; otherwise it evaluates exactly as SB3's ``EvalCallback``.
    ``zoo.patches.patched_zoo()`` puts it (and :class:`MaskedTrialEvalCallback`) in the zoo's place.

    Each evaluation also records the training process's CPU time so far (user + system, all
    threads: ``time.process_time``) as ``time/cpu_seconds``, and, with a ``log_path``, in
    ``evaluations_cpu.json`` beside ``evaluations.npz``: the curve of score against CPU time.
    Both files are written whole or not at all (a temporary file, then a rename).

    :param use_masking: evaluate with the env's action masks (the deployed policy)
    :param args: SB3's EvalCallback arguments
    :param kwargs: SB3's EvalCallback keyword arguments
    """

    def _on_step(self) -> bool:
        from .algorithms.masked import MaskedMixin

        self.use_masking = isinstance(self.model, MaskedMixin) and is_masking_supported(self.eval_env)
        evaluated = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        real = self.log_path
        if evaluated and real is not None:  # SB3 writes evaluations.npz in place: write a temp file, rename it
            self.log_path = f"{real}.tmp"
        try:
            go_on = super()._on_step()
        finally:
            self.log_path = real
        if evaluated and real is not None and os.path.exists(f"{real}.tmp.npz"):
            os.replace(f"{real}.tmp.npz", f"{real}.npz")
        if evaluated:
            self._record_cpu()
        return go_on

    def _record_cpu(self) -> None:
        cpu = time.process_time()
        self.logger.record("time/cpu_seconds", cpu)
        if self.log_path is None:
            return
        self._cpu_rows = [*getattr(self, "_cpu_rows", []),
                          {"timesteps": int(self.num_timesteps), "cpu_seconds": round(cpu, 2),
                           "mean_reward": float(self.last_mean_reward)}]
        atomic_write(f"{self.log_path}_cpu.json", lambda f: json.dump(self._cpu_rows, f, indent=1))


class MaskedTrialEvalCallback(TrialEvalCallback, MaskedEvalCallback):
    """The zoo's Optuna ``TrialEvalCallback`` (report + prune) over the masked evaluation."""


class WeightAverage(BaseCallback):
    """Exponential moving averages of the policy's weights, saved as models of their own.

    After every gradient update each average moves toward the policy's parameters,
    ``avg = decay * avg + (1 - decay) * w`` (k updates between two env steps count as k), from
    the first update on (the average starts at that update's weights). At the end of training
    each is saved beside the run's final model as ``weight_average_<decay>.zip``: the same model
    with the averaged parameters (buffers, e.g. the spectral norm's power-iteration vectors, are
    the final model's). The policy that trains, and so the run, is exactly the run without this
    callback: no random draw, no change to the weights. A resumed run starts its averages again
    at its first update (they are not in the checkpoint).

        callback: [{'sb3_pointcloud.callbacks.WeightAverage': {'decays': [0.999, 0.9997]}}]

    With ``deploy`` = one of the decays, that average also becomes the model's weights when
    training ends, so the model that ``learn`` returns (and the zoo saves as the run's final
    model) is the average; the last weights that trained are saved as ``weight_online.zip``.

    :param decays: one or more decays in (0, 1): 1 / (1 - decay) updates is the average's horizon
    :param deploy: None, or the decay whose average the model keeps at the end
    :param save_path: the folder to save into; default: the run's folder (beside ``0.monitor.csv``)
    """

    def __init__(self, decays=(0.999,), deploy: float | None = None, save_path: str | None = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        decays = [decays] if isinstance(decays, (int, float)) else list(decays)
        if not decays or any(isinstance(d, bool) or not isinstance(d, (int, float)) or not 0 < d < 1 for d in decays):
            raise ValueError(f"decays must be one or more numbers in (0, 1), got {decays!r}")
        self.decays, self.save_path = [float(d) for d in decays], save_path
        self.run_folder: str | None = None  # the zoo's run folder, when the zoo runs it
        if deploy is not None and (isinstance(deploy, bool) or deploy not in self.decays):
            raise ValueError(f"deploy must be None or one of decays {self.decays}, got {deploy!r}")
        self.deploy = None if deploy is None else float(deploy)
        self.averages: dict[float, dict[str, th.Tensor]] = {}
        self._updates = 0
        self.paths: dict = {}  # decay (or 'online') -> the file saved

    def _params(self) -> dict[str, th.Tensor]:
        return {k: v.detach() for k, v in self.model.policy.named_parameters()}

    def _init_callback(self) -> None:
        self._updates = int(getattr(self.model, "_n_updates", 0))
        self.averages = {}

    def _on_step(self) -> bool:
        self._update()
        return True

    def _update(self) -> None:
        n = int(getattr(self.model, "_n_updates", 0))
        k, self._updates = n - self._updates, n
        if k <= 0:
            return
        params = self._params()
        with th.no_grad():
            for d in self.decays:
                avg = self.averages.get(d)
                if avg is None:  # the first update: the average starts at its weights
                    self.averages[d] = {name: w.clone() for name, w in params.items()}
                    continue
                keep = d ** k
                for name, w in params.items():
                    avg[name].mul_(keep).add_(w, alpha=1.0 - keep)

    def _on_training_end(self) -> None:
        self._update()
        if not self.averages:
            return
        folder = self.save_path or _run_folder(self)
        os.makedirs(folder, exist_ok=True)
        policy = self.model.policy
        own = {k: v.detach().clone() for k, v in policy.state_dict().items()}
        try:
            for d, avg in self.averages.items():
                policy.load_state_dict({**own, **avg})
                self.paths[d] = self._save(os.path.join(folder, f"weight_average_{d:g}.zip"))
                if self.verbose:
                    print(f"weight average (decay {d:g}) over {self._updates} updates: {self.paths[d]}")
        finally:
            policy.load_state_dict(own)  # the final model stays the policy that trained ...
        if self.deploy is not None:  # ... unless an average is to be deployed
            self.paths["online"] = self._save(os.path.join(folder, "weight_online.zip"))
            policy.load_state_dict({**own, **self.averages[self.deploy]})

    def _save(self, path: str) -> str:
        tmp = f"{path[:-4]}.tmp.zip"
        self.model.save(tmp)
        os.replace(tmp, path)
        return path
