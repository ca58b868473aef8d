"""What a saved model says about itself, read without unpickling anything.

An SB3 zip holds a ``data`` JSON file beside its pickled parts (``:serialized:`` entries, the
policy class, the optimizer state). :func:`saved_data` reads only the JSON, so asking a model
file what env it expects never runs code from it. :func:`model_env_options` is the one reader
of a model's env options, for ``evaluate``, ``enjoy``, ``record-episode``, the study and the
reports: the options the model recorded when it was trained (``env_options``, from the env's
``observation_options``), or, for zips saved before models recorded them, the memory options
decoded from the observation's channel count.
"""

from __future__ import annotations

import json
import os
import zipfile
from typing import Any

from search_coverage_envs.contract import ObsLayout


def saved_data(path: str) -> dict[str, Any]:
    """The ``data`` JSON of an SB3 model zip, as plain JSON (pickled entries stay base64 text)."""
    if not os.path.isfile(path):
        raise ValueError(f"model file {path!r} does not exist")
    try:
        with zipfile.ZipFile(path) as z:
            return json.loads(z.read("data").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path!r} is not an SB3 model zip (no readable 'data' entry: {err})") from None


def model_env_options(path: str, steps: int | None = None) -> dict[str, Any]:
    """The env options a saved model was trained with: the recorded ``env_options`` (memory options
    and ``max_points``), else ``trail`` / ``time_feature`` decoded from the observation's shape;
    ``{}`` for a model of another observation. With the time feature and ``steps`` given, the
    time left counts down over ``steps`` (``time_horizon = steps``), as the evaluation plays."""
    data = saved_data(path)
    recorded = data.get("env_options")
    if isinstance(recorded, dict):
        opts = dict(recorded)
    else:
        shape = (data.get("observation_space") or {}).get("_shape")
        try:
            layout = ObsLayout.from_shape(tuple(shape))
        except (TypeError, ValueError):
            return {}
        opts = {"trail": layout.trail, "time_feature": layout.time_feature}
    if opts.get("time_feature") and steps is not None:
        opts["time_horizon"] = int(steps)
    elif not opts.get("time_feature"):
        opts.pop("time_horizon", None)
    return opts


# Keys that belong to one episode length: a protocol of another length drops them from the
# training's kwargs and takes the model's (time_horizon = the protocol's steps).
EPISODE_KEYS = ("max_episode_steps", "time_horizon")


def play_env_kwargs(env_kwargs: dict[str, Any], model: str | None = None, steps: int | None = None,
                    base: dict[str, Any] | None = None, drop: tuple[str, ...] = ()) -> dict[str, Any]:
    """The one merge of env options for playing or building an env: ``base`` (a zoo section's
    ``env_kwargs``), then the user's ``env_kwargs`` over it (without the keys ``drop``), then,
    for a saved model, the options it was trained with (:func:`model_env_options`) wherever
    the user said nothing.

    :param env_kwargs: the user's options (``--env-kwargs``, a study's settings)
    :param model: a saved model's path, or None
    :param steps: the episode length it plays (the time feature counts down over it)
    :param base: options under the user's, e.g. the shipped config section's
    :param drop: keys of ``env_kwargs`` to leave out (e.g. :data:`EPISODE_KEYS` for a protocol)
    """
    out = {**(base or {}), **{k: v for k, v in env_kwargs.items() if k not in drop}}
    if model is not None and model.endswith(".zip") and os.path.exists(model):
        for key, value in model_env_options(model, steps).items():
            out.setdefault(key, value)
    return out
