"""Copy a trained zoo run into pretrained/, laid out as rl-baselines3-zoo's rl-trained-agents.

    python scripts/ship_pretrained.py logs/main_seeds/seed1/rainbow/SearchCoverage-v0_1 \
        --algo rainbow --env SearchCoverage-v0

gives ``pretrained/<algo>/<env>_1/<env>.zip`` (the final model, or the run's file named by
``--model``, e.g. a ``callbacks.WeightAverage`` average; SB3's zip holds no replay buffer)
and ``pretrained/<algo>/<env>_1/<env>/{config.yml,args.yml}``, which ``enjoy -f pretrained``
reads. Nothing else of the run is copied. The model is inference-only: the Adam moments in
``policy.optimizer.pth`` are dropped (their parameter groups stay, so SB3's exact-match load
still works and a further ``learn`` starts Adam afresh), which halves the file.
"""

from __future__ import annotations

import argparse
import io
import os
import shutil
import sys
import zipfile


def strip_optimizer(src: str, dest: str) -> None:
    """Copy the SB3 zip ``src`` to ``dest`` with the optimizer's state (Adam's moments) emptied."""
    import torch as th

    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "policy.optimizer.pth":
                state = th.load(io.BytesIO(data), map_location="cpu", weights_only=True)
                state["state"] = {}
                buf = io.BytesIO()
                th.save(state, buf)
                data = buf.getvalue()
            zout.writestr(item, data)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", help="a zoo run folder, e.g. logs/rainbow/SearchCoverage-v0_1")
    p.add_argument("--algo", default="rainbow")
    p.add_argument("--env", default="SearchCoverage-v0")
    p.add_argument("--out", default="pretrained")
    p.add_argument("--model", default=None,
                   help="the run's model file to ship (default: <env>.zip, the final model; e.g. weight_average_0.998.zip)")
    a = p.parse_args()
    model = os.path.join(a.run, a.model or f"{a.env}.zip")
    stats = os.path.join(a.run, a.env)
    for path in (model, os.path.join(stats, "config.yml"), os.path.join(stats, "args.yml")):
        if not os.path.isfile(path):
            raise SystemExit(f"{path!r} is missing: give a finished zoo run of --env {a.env}")
    dest = os.path.join(a.out, a.algo, f"{a.env}_1")
    tmp = dest + ".tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, a.env))
    strip_optimizer(model, os.path.join(tmp, f"{a.env}.zip"))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
    for name in ("config.yml", "args.yml"):  # paths inside the checkout become relative to it
        with open(os.path.join(stats, name)) as fh:
            text = fh.read().replace(root, "")
        with open(os.path.join(tmp, a.env, name), "w") as fh:
            fh.write(text)
    shutil.rmtree(dest, ignore_errors=True)
    os.replace(tmp, dest)
    size = os.path.getsize(os.path.join(dest, f"{a.env}.zip"))
    print(f"wrote {dest} ({size / 1e6:.2f} MB model)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
