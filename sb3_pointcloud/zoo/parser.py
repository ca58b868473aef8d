"""One parser for ``train``: rl_zoo3's own, with our flags added and prefix matching off.

rl_zoo3 builds its train parser inside ``rl_zoo3.train.train()`` and parses ``sys.argv`` at
once; :func:`train_parser` runs that function only up to the parse, keeps the parser, and stops.
So every zoo flag, its type, default and choices (our algorithms among ``--algo``'s, inside
``patched_zoo()``) are the zoo's own, and argv is parsed once, in every form argparse accepts
(``--flag=value``, repeated flags: the last wins), with no prefixes (``--n-timestep`` is an
error, not ``--n-timesteps``).
"""

from __future__ import annotations

import argparse

OUR_FLAGS = ("--preset", "--arch")


class _Captured(Exception):
    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__("parser captured")
        self.parser = parser


def train_parser(prog: str = "sb3-pointcloud train") -> argparse.ArgumentParser:
    """rl_zoo3's train parser (call it inside ``patched_zoo()`` for our algorithms' names) with
    ``--preset`` and ``--arch``, and ``allow_abbrev`` off."""
    from rl_zoo3 import train as zoo_train

    original = argparse.ArgumentParser.parse_args

    def capture(self, *args, **kwargs):
        raise _Captured(self)

    argparse.ArgumentParser.parse_args = capture
    try:
        zoo_train.train()
    except _Captured as got:
        parser = got.parser
    else:  # pragma: no cover - the zoo changed how it parses
        raise RuntimeError("rl_zoo3.train.train() no longer builds its parser with parse_args()")
    finally:
        argparse.ArgumentParser.parse_args = original
    parser.prog = prog
    parser.allow_abbrev = False
    parser.add_argument("--preset", default=None,
                        help="a section <preset>-<env id> of our shipped config (e.g. paper, plain-td)")
    parser.add_argument("--arch", default=None, help="the extractor's arch string, e.g. Cs256s128h8")
    # n_timesteps None: the config's budget (the zoo's -1; an explicit value is checked, >= 1);
    # --algo defaults to ours; one torch thread (the zoo's -1, torch's default, is still there to
    # ask for): on the CPU preset's small tensors a second thread costs more CPU than it saves
    # wall time (docs/results.md, "Where a seed's CPU goes").
    parser.set_defaults(n_timesteps=None, algo="rainbow", num_threads=1)
    for action in parser._actions:
        if action.dest == "num_threads":
            action.help = "torch threads (default 1; -1: torch's default, one per core)"
    return parser
