#!/usr/bin/env bash
# Issue 23's ablation: the shipped Rainbow config (zoo_configs/rainbow.yml) with one switch set per
# variant, -n STEPS per seed, one thread each, then plain play (masked, deterministic) on layouts
# 1000-1029 (not the protocol's 0-99). Resumable: a finished (variant, seed) is skipped, a killed
# one resumes from its checkpoint. CPU time (user + system, /usr/bin/time) lands in cpu.txt, one
# line per process, and the CPU model in machine.txt, beside the evaluation
# (results/cloud_ablation/<variant>/seed<S>/).
#   STEPS=40000 bash scripts/cloud_ablation.sh base 0     # variants: see VARIANTS below
# Every SNAPSHOT_FREQ env steps (5000, the training evaluations' period; 0: none) the model is saved
# (the zoo's --save-freq), and after training each snapshot is played on the same layouts
# (scripts/area_curve.py -> area_curve.json: the area against CPU minutes, for cloud_report.py).
# WEIGHT_AVERAGE="0.998 0.999" adds callbacks.WeightAverage with those decays (the training is the
# same run): each average of the weights is saved beside the final model and played on the same
# layouts into <out>/eval_wa<decay>/, a paired comparison with the final model's eval/.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
STEPS=${STEPS:-40000}
SNAPSHOT_FREQ=${SNAPSHOT_FREQ:-5000}
WEIGHT_AVERAGE=${WEIGHT_AVERAGE:-}
variant=$1; seed=$2
# Every variant sets both switches and the network itself, so that it means the same whatever the
# YAML's default is (plain TD until 5b8fa7e, peek_term until 1166daa, peek_term_raster until 7a908d8,
# peek_term_raster_50k played by its 0.998 weight average since).
RB="alpha=0.5, beta=0.4, beta_final=1.0, side_fraction=0.0"
BOOT=("replay_buffer_kwargs:dict($RB, handle_timeout_termination=True)")   # time limits bootstrap
TERM=("replay_buffer_kwargs:dict($RB, handle_timeout_termination=False)")  # time limits as terminals
PEEK=(aux_gain_coef:1.0 "aux_gain_labels:'peek'")                          # simulator-only labels
# The network too: the point network alone (the default until 1166daa), or with the raster branch.
NET="n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], optimizer_kwargs=dict(eps=1.5e-4)"
FE="arch='Cs32h4', k=20, embed_dim=32, block_dims=(64,), attn_dim=64, egocentric=True"
POINTS=("policy_kwargs:dict($NET, features_extractor_kwargs=dict($FE))")
RASTER=("policy_kwargs:dict($NET, features_extractor_kwargs=dict($FE, raster_size=27))")
# ... with the gain head reading the raster as the pose each action leads to sees it (gain_reader='pose')
POSE=("policy_kwargs:dict($NET, gain_reader='pose', features_extractor_kwargs=dict($FE, raster_size=27))")
# ... with the gain head a linear readout of the advantage stream's hidden layer (gain_reader='advantage')
ADV=("policy_kwargs:dict($NET, gain_reader='advantage', features_extractor_kwargs=dict($FE, raster_size=27))")
# ... or the raster alone (no point network: the grid's CNN beside the agent row's embedding)
GRID=("policy_kwargs:dict($NET, features_extractor_kwargs=dict($FE, raster_size=27, point_net=False))")
net=("${POINTS[@]}")
# The YAML's env_kwargs; a variant that adds one repeats them all (the zoo's --env-kwargs replaces the dict).
MEMORY=(max_episode_steps:100 trail:True time_feature:True time_horizon:100)
envkw=()
case "$variant" in
    base) params=(aux_gain_coef:0.0 "${BOOT[@]}") ;;                       # plain TD, the old default
    term) params=(aux_gain_coef:0.0 "${TERM[@]}") ;;
    peek) params=("${PEEK[@]}" "${BOOT[@]}") ;;
    peek_term) params=("${PEEK[@]}" "${TERM[@]}") ;;                      # the default since 5b8fa7e
    peek_term_f25) params=("${PEEK[@]}" aux_gain_peek_fraction:0.25 "${TERM[@]}") ;;  # peek at 1 step in 4
    peek_term_tf8) params=("${PEEK[@]}" "${TERM[@]}" train_freq:8) ;;   # half the updates: the CPU budget
    peek_term_margin) params=("${PEEK[@]}" "${TERM[@]}" aux_margin_coef:1.0) ;;  # + DQfD's margin toward the peeked best
    peek_term_margin_fade) params=("${PEEK[@]}" "${TERM[@]}" aux_margin_coef:1.0 aux_margin_fade_score:327.9) ;;  # ... faded out from greedy's level
    reward) params=(aux_gain_coef:1.0 "aux_gain_labels:'reward'" "${BOOT[@]}") ;;  # labels every transition has
    nstep10_peek) params=(n_steps:10 "${PEEK[@]}" "${BOOT[@]}") ;;
    peek_term_n10) params=(n_steps:10 "${PEEK[@]}" "${TERM[@]}") ;;     # the default with 10-step returns
    # + a bird's-eye grid of the points in the agent's frame, read by a small CNN beside the point network
    peek_term_raster) params=("${PEEK[@]}" "${TERM[@]}"); net=("${RASTER[@]}") ;;  # the default 1166daa-7a908d8
    term_raster) params=(aux_gain_coef:0.0 "${TERM[@]}"); net=("${RASTER[@]}") ;;  # its plain-TD row
    # ... with the gain head on the taken action's reward: no simulator labels, no peeks
    term_raster_reward) params=(aux_gain_coef:1.0 "aux_gain_labels:'reward'" "${TERM[@]}"); net=("${RASTER[@]}") ;;
    peek_term_grid) params=("${PEEK[@]}" "${TERM[@]}"); net=("${GRID[@]}") ;;       # the raster alone: the CPU budget
    # + the greedy teacher in exploration: half the exploratory steps take the peeked best action
    peek_term_raster_eg50) params=("${PEEK[@]}" "${TERM[@]}" explore_greedy:0.5); net=("${RASTER[@]}") ;;
    peek_term_grid_eg50) params=("${PEEK[@]}" "${TERM[@]}" explore_greedy:0.5); net=("${GRID[@]}") ;;  # ... on the raster alone
    # + Q split into the gain head's first reward and the categorical head's return after it
    peek_term_raster_split) params=("${PEEK[@]}" "${TERM[@]}" aux_gain_split:True); net=("${RASTER[@]}") ;;
    # the raster default trained 50k steps (40k shipped): what the rest of the 30 CPU-minute budget buys
    # (the variant fixes its step count; epsilon reaches 0 at 25k, half the run, as the YAML's fraction says)
    peek_term_raster_50k) params=("${PEEK[@]}" "${TERM[@]}"); net=("${RASTER[@]}"); STEPS=50000 ;;
    # the gain head reads the grid from each action's next pose, one reader shared by the six (scripts/gain_probe.py)
    peek_term_raster_pose) params=("${PEEK[@]}" "${TERM[@]}"); net=("${POSE[@]}") ;;
    # 20-step returns (3 in the default), as data-efficient Rainbow uses
    peek_term_raster_n20) params=(n_steps:20 "${PEEK[@]}" "${TERM[@]}"); net=("${RASTER[@]}") ;;
    # gamma 0.9: the near term weighs more, as the area under the curve does
    peek_term_raster_g90) params=("${PEEK[@]}" "${TERM[@]}" gamma:0.9); net=("${RASTER[@]}") ;;
    # the gain head's loss weighted 4x: the shared features are pushed harder to read what a move reveals
    peek_term_raster_c4) params=(aux_gain_coef:4.0 "aux_gain_labels:'peek'" "${TERM[@]}"); net=("${RASTER[@]}") ;;
    # + the frontier: unobserved cells beside observed floor become points of their own class
    peek_term_raster_frontier) params=("${PEEK[@]}" "${TERM[@]}"); net=("${RASTER[@]}"); envkw=("${MEMORY[@]}" frontier:True) ;;
    # an update every 2 env steps (4 in the default): twice the updates on the same data (the snapshots
    # were still rising at 40k; half the updates, peek_term_tf8, lost area)
    peek_term_raster_tf2) params=("${PEEK[@]}" "${TERM[@]}" train_freq:2); net=("${RASTER[@]}") ;;
    # ... at the default's CPU cost: 30k env steps with an update every 2 (12.5k updates after the 5k warm-up, against
    # the default's 11.25k over 50k): a higher replay ratio, as data-efficient Rainbow uses, bought with fewer env steps and peeks
    peek_term_raster_30k_tf2) params=("${PEEK[@]}" "${TERM[@]}" train_freq:2); net=("${RASTER[@]}"); STEPS=30000 ;;
    # ... at 40k env steps: 17.5k updates (1.56x the default's), about 1.3x its CPU: what the extra updates buy
    peek_term_raster_40k_tf2) params=("${PEEK[@]}" "${TERM[@]}" train_freq:2); net=("${RASTER[@]}"); STEPS=40000 ;;
    # the new default (50k steps) with 1-step returns (3 in the default): 10- and 20-step returns lost the
    # first 10 steps most (45-46 points behind greedy at step 5, the default 23-30), so the other way
    peek_term_raster_50k_n1) params=(n_steps:1 "${PEEK[@]}" "${TERM[@]}"); net=("${RASTER[@]}"); STEPS=50000 ;;
    # the new default (50k steps) with the gain head read from the advantage stream's hidden layer: the head
    # picks a most-gaining action twice as often as Q does (67 % against 37 % in the first 5 steps), so the
    # gain loss shapes the layer the advantages are read from, a softer coupling than the split Q
    peek_term_raster_50k_adv) params=("${PEEK[@]}" "${TERM[@]}"); net=("${ADV[@]}"); STEPS=50000 ;;
    # the new default (50k steps) with the gain head on lookahead-2-seen's two-step values and no margin: the
    # margin toward that teacher lifted steps 5-30 and cost the end (peek_term_raster_seen2_margin); this is
    # the labels alone, the features shaped by a two-step reading of what the observation shows
    peek_term_raster_50k_seen2) params=(aux_gain_coef:1.0 "aux_gain_labels:'seen2'" "${TERM[@]}"); net=("${RASTER[@]}"); STEPS=50000 ;;
    # ... with the margin toward lookahead-2-seen kept to the first 20 steps of each episode (aux_margin_until 0.2):
    # the full-episode margin lifted steps 5-20 (+14, +8, +8), less at 30 (+4), and cost the end (-11 at step 100)
    peek_term_raster_50k_seen2_early) params=(aux_gain_coef:1.0 "aux_gain_labels:'seen2'" aux_margin_coef:1.0 aux_margin_until:0.2 "${TERM[@]}"); net=("${RASTER[@]}"); STEPS=50000 ;;
    # DQfD's demonstrations: lookahead-2-seen plays the first 5000 steps (the warm-up, 50 episodes), those rows stay
    # in the replay marked, and the margin teaches them alone, toward the teacher's move; the agent's own rows
    # are left to TD (every earlier margin taught the agent's own states and lost the end)
    peek_term_raster_50k_demo) params=("${PEEK[@]}" "${TERM[@]}" demo_steps:5000 "demo_teacher:'lookahead-2-seen'" aux_margin_coef:1.0); net=("${RASTER[@]}"); STEPS=50000 ;;
    # ... the control: the same teacher episodes in the replay, no margin (TD alone learns from them)
    peek_term_raster_50k_demo_td) params=("${PEEK[@]}" "${TERM[@]}" demo_steps:5000 "demo_teacher:'lookahead-2-seen'"); net=("${RASTER[@]}"); STEPS=50000 ;;
    # the new default (50k steps) with epsilon at 0 by 10k steps (exploration_fraction 0.2; 0.5 in the default, 0 at 25k):
    # the gain head's peek labels teach reading on any state, so the exploration schedule, never varied in issue 23,
    # may be paying for random moves after the head has made the greedy play worth learning from
    peek_term_raster_50k_ef20) params=("${PEEK[@]}" "${TERM[@]}" exploration_fraction:0.2); net=("${RASTER[@]}"); STEPS=50000 ;;
    # ... and the other way, epsilon at 0 by 40k steps (exploration_fraction 0.8): ef20 lost a little early and at the end
    # (346.8 / 297.5 as deployed against 350.5 / 301.0), so more random moves, not fewer
    peek_term_raster_50k_ef80) params=("${PEEK[@]}" "${TERM[@]}" exploration_fraction:0.8); net=("${RASTER[@]}"); STEPS=50000 ;;
    # learning rate 5e-4 (2.5e-4 in the default): the same question at the default's cost
    peek_term_raster_lr5) params=("${PEEK[@]}" "${TERM[@]}" learning_rate:0.0005); net=("${RASTER[@]}") ;;
    # the margin toward a teacher the observation can follow: lookahead-2-seen (the look-ahead on the room and
    # the objects the observation shows); the gain head learns its two-step values ('seen2' labels)
    peek_term_raster_seen2_margin) params=(aux_gain_coef:1.0 "aux_gain_labels:'seen2'" aux_margin_coef:1.0 "${TERM[@]}"); net=("${RASTER[@]}") ;;
    # ... with the margin faded out once the training evaluations pass greedy's 327.9 (the margin lifted the first
    # 10 steps and cost the last 50: the teacher early, TD late)
    peek_term_raster_seen2_margin_fade) params=(aux_gain_coef:1.0 "aux_gain_labels:'seen2'" aux_margin_coef:1.0 aux_margin_fade_score:327.9 "${TERM[@]}"); net=("${RASTER[@]}") ;;
    *) echo "unknown variant $variant" >&2; exit 2 ;;
esac
params+=("${net[@]}")
# The callbacks are set here too (-params replaces the YAML's list), so that a variant's final model is the
# weights that trained whatever the YAML deploys: the checkpoint, and WEIGHT_AVERAGE's averages beside it.
CKPT="{'sb3_pointcloud.callbacks.ResumableCheckpoint': {'save_freq': 10000}}"
if [ -n "$WEIGHT_AVERAGE" ]; then
    params+=("callback:[$CKPT, {'sb3_pointcloud.callbacks.WeightAverage': {'decays': [${WEIGHT_AVERAGE// /, }]}}]")
else
    params+=("callback:[$CKPT]")
fi
run=logs/cloud_ablation/$variant/seed$seed
out=results/cloud_ablation/$variant/seed$seed
# The zoo writes each process's run to a new folder (_1, then _2 for a resumed one ...): the
# newest file of a name across them is the latest checkpoint, or the final model.
latest() { ls -v "$run"/rainbow/SearchCoverage-v0_*/"$1" 2>/dev/null | tail -n 1; }
zip=$(latest SearchCoverage-v0.zip || true)
mkdir -p "$out"
if [ -z "$zip" ]; then
    resume=()
    ckpt=$(latest checkpoint/model.zip || true)
    [ -n "$ckpt" ] && resume=(-i "$ckpt")
    extra=()
    [ ${#params[@]} -gt 0 ] && extra=(-params "${params[@]}")
    [ ${#envkw[@]} -gt 0 ] && extra+=(--env-kwargs "${envkw[@]}")
    [ "$SNAPSHOT_FREQ" -gt 0 ] && extra+=(--save-freq "$SNAPSHOT_FREQ")
    # The CPU model and the load at the start beside the CPU time (one line per process, as
    # cpu.txt): the same config cost 23-26 CPU-minutes a seed in one session and 47-52 in another.
    echo "$(lscpu | sed -n 's/^Model name: *//p') family $(lscpu | sed -n 's/^CPU family: *//p') model" \
         "$(lscpu | sed -n 's/^Model: *//p') | $(grep -o -w -E 'avx2|avx512f|amx_tile' /proc/cpuinfo | sort -u | tr '\n' ' ')" \
         "| load $(cut -d' ' -f1-3 /proc/loadavg)" >> "$out/machine.txt"
    OMP_NUM_THREADS=1 /usr/bin/time -a -o "$out/cpu.txt" -f '%U %S %e' \
        $PY -m sb3_pointcloud train --algo rainbow --env SearchCoverage-v0 -n "$STEPS" -f "$run" \
        --eval-freq 5000 --eval-episodes 5 --seed "$seed" --num-threads 1 "${resume[@]}" "${extra[@]}"
    zip=$(latest SearchCoverage-v0.zip)
fi
cp "$(dirname "$zip")/evaluations_cpu.json" "$out/" 2>/dev/null || true
if [ ! -f "$out/eval/summary.json" ]; then
    cp "$zip" "$run.zip"  # a short, distinct agent label
    OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "$run.zip" --seed 1000 --episodes 30 --steps 100 \
        --out "$out/eval" --no-progress
fi
for d in $WEIGHT_AVERAGE; do
    wa=$(latest "weight_average_$d.zip" || true)
    if [ -z "$wa" ]; then echo "no weight_average_$d.zip under $run (a resumed run saves its own)" >&2; continue; fi
    if [ ! -f "$out/eval_wa$d/summary.json" ]; then
        cp "$wa" "$run-wa$d.zip"
        OMP_NUM_THREADS=1 $PY -m sb3_pointcloud evaluate --agents "$run-wa$d.zip" --seed 1000 --episodes 30 --steps 100 \
            --out "$out/eval_wa$d" --no-progress
    fi
done
if [ "$SNAPSHOT_FREQ" -gt 0 ]; then  # resumable: snapshots already played are skipped
    OMP_NUM_THREADS=1 $PY scripts/area_curve.py "$run" "$out" --no-progress
fi
