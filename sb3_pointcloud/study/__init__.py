"""A grid of training runs (archs x seeds x other factors) as the trials of one Optuna study.

``python -m sb3_pointcloud study --study-dir results/arch_study --archs Cs32h1 Cs32h8 --seeds 0 1 2``

Each trial is one grid point (Optuna's ``GridSampler``, in the order given: every seed of the
first arch, then the next arch): it trains with the zoo pipeline and
our config for ``--algo`` / ``--env``, the arch and the study's widths put into the policy's
extractor, with masked evaluations every ``--eval-freq`` steps; then it plays the paper's
protocol (``--protocol-episodes`` x ``--protocol-steps``, layouts ``0..N-1``). The trial's value
is the protocol's mean points at the last step; its user attributes hold the learning curves
(the training episodes' returns and the masked evaluations), the protocol's per-layout finals
and AUCs, and its timing, so a report needs only the storage. Files go to
``<study-dir>/runs/<grid point>/``.

Storage: by default a journal file, ``<study-dir>/journal.log``; with ``--storage
postgresql://...`` (or any SQLAlchemy URL) a database, so several workers on one machine or
many take grid points from the same study. Faults:

- A killed worker's grid point runs again: its trial is failed once its heartbeat is older than
  ``--grace-period`` (RDB storage: Optuna's own heartbeat; journal: a heartbeat file per trial
  in ``<study-dir>/heartbeats/``, checked when a worker starts), and Optuna's
  ``RetryHeartbeatStaleTrialCallback`` queues the same grid point again. The rerun resumes from the
  killed run's last checkpoint (model + replay buffer) when there is one.
- A finished trial is never lost: it is in the storage (the journal is append-only), and its
  files are written atomically.
"""

from .sampler import grid_key, ordered_grid_sampler, parse_factor, search_space
from .settings import STUDY_WIDTHS, check_study_config, check_worker_args, study_config
from .storage import JOURNAL_NAME, FileHeartbeat, fail_stale_journal_trials, open_storage, repair_journal
from .trial import CURVE_POINTS, run_trial
from .worker import add_parser, run_worker

__all__ = ["CURVE_POINTS", "JOURNAL_NAME", "STUDY_WIDTHS", "FileHeartbeat", "add_parser", "check_study_config",
           "check_worker_args", "fail_stale_journal_trials", "grid_key", "open_storage", "ordered_grid_sampler",
           "parse_factor", "repair_journal", "run_trial", "run_worker", "search_space", "study_config"]
