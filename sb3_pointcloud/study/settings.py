"""What every worker of a study must agree on, checked before it is stored."""

from __future__ import annotations

import json

from ..arch import ArchSpec
from .sampler import parse_factor

# One reduced width for every arch of the study: the CPU preset's channels, with a
# second block as wide as the first. The paper's widths are embed 64, blocks (128, 256), D 256.
STUDY_WIDTHS = {"k": 20, "embed_dim": 32, "block_dims": (64, 64), "attn_dim": 64, "egocentric": True}
JOURNAL_NAME = "journal.log"
CURVE_POINTS = 200  # the training-return curve is kept at most this many points per trial


def study_config(args) -> dict:
    """What every worker of a study must agree on (kept as the study's user attribute)."""
    for arch in args.archs:
        ArchSpec.parse(arch)
    for seed in args.seeds:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"--seeds must be whole numbers >= 0, got {seed!r}")
    for item in args.hyperparams or []:
        if ":" not in item or not item.split(":", 1)[0]:
            raise ValueError(f"-params expects key:value items, got {item!r}")
    if len(set(args.archs)) != len(args.archs) or len(set(args.seeds)) != len(args.seeds):
        raise ValueError(f"--archs and --seeds must be distinct, got {args.archs} and {args.seeds}")
    for name in ("n_timesteps", "eval_freq", "eval_episodes", "protocol_episodes", "protocol_steps"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    widths = dict(STUDY_WIDTHS)
    widths.update(json.loads(args.widths) if args.widths else {})
    factors = dict(parse_factor(f) for f in (args.factor or []))
    return {
        "algo": args.algo, "env": args.env, "archs": list(args.archs), "seeds": [int(s) for s in args.seeds],
        "factors": factors, "n_timesteps": int(args.n_timesteps), "eval_freq": int(args.eval_freq),
        "eval_episodes": int(args.eval_episodes), "protocol_episodes": int(args.protocol_episodes),
        "protocol_steps": int(args.protocol_steps), "widths": {k: list(v) if isinstance(v, tuple) else v
                                                              for k, v in widths.items()},
        "hyperparams": dict(kv.split(":", 1) for kv in (args.hyperparams or [])),
        "env_kwargs": _parse_env_kwargs(args.env_kwargs),
    }


def check_worker_args(args) -> None:
    """The worker's own settings: positive heartbeats, grace periods and trial counts."""
    for name, low in (("heartbeat", 1), ("grace_period", 1), ("max_retry", 0)):
        if getattr(args, name) < low:
            raise ValueError(f"--{name.replace('_', '-')} must be >= {low}, got {getattr(args, name)}")
    if args.grace_period <= args.heartbeat:
        raise ValueError(f"--grace-period ({args.grace_period} s) must exceed --heartbeat ({args.heartbeat} s), or "
                         "a live trial would be taken for a dead one")
    if args.n_trials is not None and args.n_trials < 1:
        raise ValueError(f"--n-trials must be >= 1, got {args.n_trials}")


def check_study_config(config: dict) -> None:
    """Build the env and the model of every arch and factor value once, so that a typo (an algo,
    an env id or kwarg, a factor, a width) is a clear error before the settings are stored."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import search_coverage_envs  # noqa: F401  (registers the ids)

    from ..algorithms import ALGORITHMS
    from ..model_files import play_env_kwargs
    from ..zoo import config_kwargs, config_section

    if config["algo"] not in ALGORITHMS:
        raise ValueError(f"--algo must be one of {sorted(ALGORITHMS)}, got {config['algo']!r}")
    section = config_section(config["algo"], config["env"])
    env_kwargs = play_env_kwargs(config["env_kwargs"], base=section.get("env_kwargs"))
    try:
        env = gym.make(config["env"], **env_kwargs)
    except Exception as err:  # noqa: BLE001 - any failure to build is the user's setting
        raise ValueError(f"--env {config['env']!r} with --env-kwargs {config['env_kwargs']}: {err}") from None
    vec = DummyVecEnv([lambda: env])
    cls = ALGORITHMS[config["algo"]]
    # -params: each value as the zoo evaluates it; those that are the algorithm's arguments are
    # built below with the rest (gamma:5 is refused here, before the study is stored).
    params = _evaluated_params(config["hyperparams"])
    accepted = _constructor_args(cls)
    built = {k: v for k, v in params.items() if k in accepted}
    choices = [{}] + [{name: v} for name, values in config["factors"].items() for v in values]
    try:
        for arch in config["archs"]:
            for factor in choices[: 1 if arch != config["archs"][0] else None]:
                pk = _policy_kwargs(section, config, arch)
                # a tiny buffer and no warm-up unless the factor or -params set them
                kwargs = {"buffer_size": 1, "learning_starts": 0, **built, **factor}
                cls(section["policy"], vec, policy_kwargs=pk,
                    replay_buffer_kwargs=config_kwargs(section, "replay_buffer_kwargs"), **kwargs)
    except (TypeError, ValueError) as err:
        where = f"arch {arch}" + (f", --factor {next(iter(factor))}={next(iter(factor.values()))!r}" if factor else "")
        given = f", -params {config['hyperparams']}" if config["hyperparams"] else ""
        raise ValueError(f"{where}, --widths {config['widths']}{given}: {err}") from None
    finally:
        vec.close()


def _evaluated_params(hyperparams: dict[str, str]) -> dict:
    """``-params`` values as rl_zoo3 reads them (Python expressions), or a ValueError naming the key."""
    out = {}
    for key, text in hyperparams.items():
        try:
            out[key] = eval(text) if isinstance(text, str) else text  # noqa: S307 - as the zoo's -params
        except Exception as err:  # noqa: BLE001 - any failure is the user's text
            raise ValueError(f"-params {key}:{text}: not a Python value the zoo can read ({type(err).__name__}: "
                             f"{err})") from None
    return out


def _constructor_args(cls) -> set[str]:
    """The keyword arguments ``cls`` and the SB3 classes it passes ``**kwargs`` to accept."""
    import inspect

    names = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        names |= {p.name for p in inspect.signature(init).parameters.values()
                  if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    return names - {"self", "policy", "env", "policy_kwargs", "replay_buffer_kwargs", "_init_setup_model"}


def _policy_kwargs(section: dict, config: dict, arch: str) -> dict:
    """The shipped config's policy_kwargs with the study's widths and ``arch`` in the extractor."""
    from ..zoo import config_kwargs

    pk = config_kwargs(section, "policy_kwargs")
    fe = dict(pk.get("features_extractor_kwargs", {}))
    fe.update({k: tuple(v) if isinstance(v, list) else v for k, v in config["widths"].items()})
    spec = ArchSpec.parse(arch)
    fe["arch"] = str(spec)
    fe["block_dims"] = tuple(fe.get("block_dims", ()))[: max(len(spec.blocks), 1)]
    pk["features_extractor_kwargs"] = fe
    return pk


def _parse_env_kwargs(items) -> dict:
    from ..experiment import parse_kwargs

    return parse_kwargs(items)
