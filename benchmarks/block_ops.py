"""The micro-measurements behind the fused embedding block (issue 12), on the CPU preset's shapes.

A (B*S, K, C) = (1024, 20, 64) grouped tensor and its (B*S*K, 64) x (64, 64) matmul; kNN
selection on (32, 32, 414) distances. Medians of 30 calls, in milliseconds.

    python benchmarks/block_ops.py [--json out.json]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch as th
from _report import emit


def _ms(fn, n: int = 30) -> float:
    for _ in range(3):
        fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(1e3 * statistics.median(times), 3)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", default=None)
    args = p.parse_args()
    g = th.Generator().manual_seed(0)
    z = th.randn(1024, 20, 64, generator=g)
    h, w = th.randn(20480, 64, generator=g).relu_(), th.randn(64, 64, generator=g)
    d = th.rand(32, 32, 414, generator=g)
    d2, dn = d.view(1024, 414), d.view(1024, 414).numpy()
    res = {
        "threads": th.get_num_threads(),
        "max_with_indices_over_K": _ms(lambda: z.max(dim=1)),
        "amax_over_K": _ms(lambda: z.amax(dim=1)),
        "mm_fp32": _ms(lambda: h @ w.T),
        "mm_bf16": _ms(lambda: h.bfloat16() @ w.bfloat16().T),
        "weight_grad_AtB": _ms(lambda: h.t() @ h),
        "weight_grad_AtB_chunked_8": _ms(lambda: th.bmm(h.view(8, 2560, 64).transpose(1, 2), h.view(8, 2560, 64)).sum(0)),
        "knn_topk": _ms(lambda: d2.topk(20, dim=-1, largest=False)),
        "knn_kthvalue": _ms(lambda: d2.kthvalue(20, dim=-1)),
        "knn_sort": _ms(lambda: d2.sort(dim=-1)),
        "knn_numpy_argpartition": _ms(lambda: np.argpartition(dn, 20, axis=1)[:, :20]),
    }
    emit(res, args.json)


if __name__ == "__main__":
    main()
