"""The paper's architecture strings, ``NsXXX[sXXX...]hX``, and their parsed form.

- ``N`` is ``C`` (classification embedding: each block's centroids are the first ``XXX``
  points in farthest-point order, and their neighbours come from all of the block's input
  points) or ``S`` (segmentation embedding: FPS is skipped, the block keeps its first ``XXX``
  points and every kept point is a centroid, with neighbours among the kept points).
- ``sXXX`` repeats once per embedding block; ``s0`` everywhere means no embedding blocks
  (the paper's ablation ``Ss0s0h8``).
- ``hX`` is the number of attention heads.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass

GRAMMAR = "N s<samples> [s<samples> ...] h<heads>, N in {C, S}, e.g. Cs256s128h8, Ss512s512h1, Ss0s0h8"
_TOKEN = re.compile(r"(s)(\d+)|(h)(\d+)")
PAPER_ARCHS = ("Cs256s128h1", "Cs256s128h8", "Ss512s512h1", "Ss256s128h8", "Cs32h1", "Cs32h8", "Ss0s0h8")


@dataclass(frozen=True)
class ArchSpec:
    mode: str  # "C" or "S"
    samples: tuple[int, ...]  # per block; all zero means no blocks
    heads: int

    @property
    def blocks(self) -> tuple[int, ...]:
        """Sample counts of the embedding blocks that exist (empty for ``s0``)."""
        return () if all(s == 0 for s in self.samples) else self.samples

    def __str__(self) -> str:
        return self.mode + "".join(f"s{s}" for s in self.samples) + f"h{self.heads}"

    @classmethod
    def parse(cls, text: str) -> ArchSpec:
        if isinstance(text, ArchSpec):
            return text
        if not isinstance(text, str) or not text:
            raise ValueError(f"arch must be a string ({GRAMMAR}), got {text!r}")
        mode, rest = text[0], text[1:]
        if mode not in "CS":
            raise ValueError(f"arch {text!r}: the first letter must be C or S, got {mode!r}; grammar: {GRAMMAR}")
        samples: list[int] = []
        heads = None
        pos = 0
        while pos < len(rest):
            m = _TOKEN.match(rest, pos)
            if m is None or heads is not None:
                raise ValueError(f"arch {text!r}: cannot read {rest[pos:]!r} at position {pos + 1}; grammar: {GRAMMAR}")
            if m.group(1):
                samples.append(int(m.group(2)))
            else:
                heads = int(m.group(4))
            pos = m.end()
        if not samples:
            raise ValueError(f"arch {text!r}: needs at least one s<samples>; grammar: {GRAMMAR}")
        if heads is None or heads < 1:
            raise ValueError(f"arch {text!r}: needs h<heads> with heads >= 1 at the end; grammar: {GRAMMAR}")
        zeros = [s == 0 for s in samples]
        if any(zeros) and not all(zeros):
            raise ValueError(f"arch {text!r}: s0 means no embedding blocks, so every block must be s0 or none")
        if any(b > a for a, b in zip(samples, samples[1:])):
            raise ValueError(f"arch {text!r}: sample counts must not grow from block to block, got {samples}")
        return cls(mode, tuple(samples), heads)

    def check_coverage(self, n_points: int, k: int) -> list[str]:
        """Warn where a block breaks the paper's coverage condition |P_b| < |P_fps,b| * K."""
        problems = []
        n_in = n_points
        for b, s in enumerate(self.blocks):
            s_eff = min(s, n_in)
            if self.mode == "C" and not n_in < s_eff * k:
                problems.append(
                    f"arch {self}: block {b + 1} has {n_in} input points but only {s_eff} centroids x K={k} "
                    f"neighbours, so some points may reach no centroid (the paper asks |P_b| < |P_fps,b| * K)"
                )
            n_in = s_eff
        for p in problems:
            warnings.warn(p, stacklevel=3)
        return problems
