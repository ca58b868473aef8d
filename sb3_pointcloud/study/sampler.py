"""The study's grid: factors, grid keys, the search space and the ordered grid sampler."""

from __future__ import annotations

import ast
import re
from typing import Any


def parse_factor(text: str) -> tuple[str, list]:
    """``name=v1,v2,...`` (values as Python literals) -> (name, [v1, v2, ...])."""
    if "=" not in text:
        raise ValueError(f"--factor expects name=v1,v2,..., got {text!r}")
    name, values = text.split("=", 1)
    name = name.strip()
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in ("arch", "seed"):
        raise ValueError(f"--factor name must be a hyperparameter name other than arch/seed, got {name!r}")
    out = []
    for v in values.split(","):
        try:
            out.append(ast.literal_eval(v.strip()))
        except (ValueError, SyntaxError):
            out.append(v.strip())
    if not out or len(set(map(repr, out))) != len(out):
        raise ValueError(f"--factor {name}: give distinct values, got {values!r}")
    return name, out


def grid_key(params: dict[str, Any]) -> str:
    """A folder name for a grid point: ``arch=Cs32h1,seed=0[,name=value...]``."""
    items = [("arch", params["arch"]), ("seed", params["seed"])] + sorted(
        (k, v) for k, v in params.items() if k not in ("arch", "seed"))
    return ",".join(f"{k}={v}" for k, v in items).replace("/", "_").replace(" ", "")


def search_space(config: dict) -> dict[str, list]:
    return {"arch": config["archs"], "seed": config["seeds"], **config["factors"]}


def ordered_grid_sampler(space: dict[str, list]):
    """Optuna's GridSampler, taking the grid points in the order given (archs as listed, every
    seed of an arch before the next arch) instead of its seeded shuffle: a study stopped early
    then holds complete sets of seeds for the first archs, which the claims need."""
    from optuna.samplers import GridSampler

    class OrderedGridSampler(GridSampler):
        def __init__(self, search_space):
            super().__init__(search_space, seed=0)
            names = sorted(search_space)  # GridSampler's own order of a grid point's values
            rank = {n: {repr(v): i for i, v in enumerate(search_space[n])} for n in names}
            order = ["arch", "seed", *[n for n in names if n not in ("arch", "seed")]]
            self._all_grids.sort(key=lambda g: [rank[n][repr(g[names.index(n)])] for n in order])

        def before_trial(self, study, trial) -> None:
            # GridSampler gives trial n grid point n while n < grid size, and then a random
            # free one: a failed trial and its retry use up two trial numbers for one point, so
            # every point after it would move up and the skipped ones run last. Take the first
            # free point instead (a queued retry keeps its own, as in GridSampler).
            from optuna.trial import TrialState

            if "grid_id" in trial.system_attrs or "fixed_params" in trial.system_attrs:
                return
            trials = study._storage.get_all_trials(study._study_id, deepcopy=False)
            held = {t.system_attrs["grid_id"]: t.state for t in trials if "grid_id" in t.system_attrs
                    and t.number != trial.number and (t.state.is_finished() or t.state in (TrialState.RUNNING,
                                                                                           TrialState.WAITING))}
            grids = range(len(self._all_grids))
            free = [g for g in grids if g not in held]
            # All started: as GridSampler, one not finished yet (the study then stops), else any.
            free = free or [g for g in grids if not held[g].is_finished()] or list(grids)
            study._storage.set_trial_system_attr(trial._trial_id, "search_space", self._search_space)
            study._storage.set_trial_system_attr(trial._trial_id, "grid_id", free[0])

    return OrderedGridSampler(space)
