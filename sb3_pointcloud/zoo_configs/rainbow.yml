# Rainbow (the paper's agent) for rl_zoo3: `python -m sb3_pointcloud train --algo rainbow --env ...`
# Keys are env ids. `policy` must be a string (the zoo reads YAML with safe_load); string
# policy_kwargs are eval'd by the zoo. Numbers use !!float as in rl-baselines3-zoo.

# CPU preset: the extractor's CPU_PRESET (its learner speed: docs/results.md; see the
# README), the paper's exploration and Rainbow settings scaled to a CPU budget.
SearchCoverage-v0: &cpu
  policy: 'PointCloudPolicy'
  # 50k steps with the weights averaged for deployment (WeightAverage below): 350.5 / area 301.0 on
  # layouts 1000-1029 over 5 seeds, the final weights without the average 346.3 / 297.7, the same
  # config at 40k steps 347.2 / 296.4 (results.md, "Longer training and averaged weights").
  # 40k steps with the gain head, time-limit terminals and the raster branch: 347.2 / area
  # 296.4 on layouts 1000-1029 over 5 seeds (without the raster 341.6 / 288.5 over 4; plain TD,
  # aux_gain_coef 0, 327.6 / 257.2 over 3), in 38-42 CPU-minutes a seed with 5 runs on a 2-core
  # VM; 24.5 with 3 runs, 22.9 alone, since the env keeps each pose's scan for the layout (results.md,
  # "Reading the cloud", "The raster branch", "The raster alone" and "The greedy teacher").
  # explore_greedy (the greedy teacher in exploration) stays 0: level with this over 5 seeds;
  # aux_gain_split (Q = the gain head's first reward + the rest) stays off: level in area and
  # 6 points behind at step 100 over 3 seeds (results.md, "The split Q").
  # env_kwargs frontier (the map's unknown edge as points) stays off: level over 3 seeds
  # (results.md, "The frontier in the observation").
  # policy_kwargs gain_reader='pose' (the gain head on the grid from each action's next pose)
  # stays off: 11 / 33 points behind over 3 seeds, 34 CPU-min a seed (results.md, "What the
  # observation shows of a move"); gain_reader='advantage' (the head on the advantage stream's hidden
  # layer) stays off: +9 at step 10, level in its final weights' area, 4 behind as deployed (the
  # 0.998 average) over 3 seeds (results.md, "The gain head read from the advantage stream").
  n_timesteps: !!float 5e4
  # Episodes as long as the evaluation's (the registered id's TimeLimit is the paper's 65), with
  # the episode memory: the trail of visited cells and the time left (time_horizon = the
  # episode length, which gym.make's max_episode_steps does not pass to the env). The zoo
  # replaces this whole dict when --env-kwargs is given, so repeat all four there.
  env_kwargs:
    max_episode_steps: 100
    trail: true
    time_feature: true
    time_horizon: 100
  env_wrapper:
    - sb3_pointcloud.wrappers.CollisionFreeWrapper:
        on_illegal: collide  # the zoo's EvalCallback predicts without masks
  callback:
    - sb3_pointcloud.callbacks.ResumableCheckpoint:  # model + replay buffer, atomically, for -i after a kill
        save_freq: 10000
    # The final model is the weights' moving average over the last ~500 updates (2k env steps); the
    # weights that trained are saved beside it as weight_online.zip. Training is unchanged.
    - sb3_pointcloud.callbacks.WeightAverage:
        decays: [0.998]
        deploy: 0.998
  learning_rate: !!float 2.5e-4
  buffer_size: 100000
  learning_starts: 5000
  batch_size: 32
  # 0.95: the same level late, much faster early (docs/results.md, "The main job")
  # (0.9 with the raster default: level in area, 5 points behind at step 100 over 3 seeds,
  # results.md, "Gamma 0.9")
  gamma: 0.95
  # 4: an update every 2 env steps lost or was level over 3 seeds each (30k steps 348.8 / 298.3, 40k
  # 346.2 / 293.9, as deployed; results.md, "Twice the replay ratio")
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 2000
  # 0.5: epsilon at 0 by 10k steps (0.2) or by 40k (0.8) did not gain over 3 seeds each, 346.8 / 297.5
  # and 346.5 / 297.0 as deployed (results.md, "The exploration schedule")
  exploration_fraction: 0.5
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.0
  n_steps: 3
  prioritized: true
  # side_fraction=0: collisions stay out of C51's batches. Mixed in (even 3 %), their delta-at-0
  # targets dominate the cross-entropy and the policy collapses to turning in place
  # (docs/results.md). The masks keep collisions out at run time.
  # handle_timeout_termination=False: a time limit is a terminal, right because the time left is
  # in the observation (time_feature; Pardo et al. 2018).
  replay_buffer_kwargs: "dict(alpha=0.5, beta=0.4, beta_final=1.0, side_fraction=0.0, handle_timeout_termination=False)"
  # The gain head: an auxiliary loss that predicts log(1 + the points) each action would bring,
  # labelled by the simulator's peek in training only (privileged labels; the deployed policy
  # sees only its observation). aux_gain_coef: 0.0 gives plain TD, the paper's setting.
  # (4.0: the head reads a little better, Q does not follow; 7.7 / 5.3 points behind over 3 seeds,
  # results.md, "The gain head weighted 4x")
  # aux_gain_labels 'reward' (the taken action's reward: no simulator labels, no peeks) is the
  # candidate without privileged signals: 342.3 / 291.1 over 5 seeds, 5 points behind this, in
  # ~10 % less CPU (results.md, "The gain head on rewards alone").
  # aux_gain_labels 'seen2' with aux_margin_coef 1 (lookahead-2-seen, the look-ahead on what the
  # observation shows, as the teacher) stays off: +14 at step 5, -11 at step 100, the area level
  # over 3 seeds, faded or not, in 25 % more CPU (results.md, "The seen twin as the teacher").
  # demo_steps (DQfD's demonstrations: lookahead-2-seen plays the first 5000 steps) stays 0: with the
  # margin on those rows 12.8 / 11.5 points behind, without it level, over 3 seeds each (results.md,
  # "Demonstrations in the replay").
  aux_gain_coef: 1.0
  aux_gain_labels: 'peek'
  # raster_size=27: beside the point network, a bird's-eye grid of the points in the agent's
  # frame (27 x 27 cells over the whole scene) read by a small CNN (docs/network.md).
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(arch='Cs32h4', k=20, embed_dim=32, block_dims=(64,), attn_dim=64, egocentric=True, raster_size=27), optimizer_kwargs=dict(eps=1.5e-4))"

# Clutter trains the open room's default (50k steps, the 0.998 average deployed): on its layouts
# 1000-1029 the average played 347.5 / area 296.4 over 3 seeds against its own trained weights'
# 340.9 / 290.4 (greedy 328.1 / 293.1); on the protocol 346.4 / 295.0 (the 40k final weights
# 342.3 / 291.5; greedy 323.1 / 292.6): results.md, "The new default on Clutter".
SearchCoverage-Clutter-v0:
  <<: *cpu

# MultiRoom keeps what it was measured with: 40k steps, the final weights (no average).
# 3 seeds at 40k steps: 511.4 / area 355.5 on the protocol, level with frontier
# (523.7 / 354.4), behind lookahead-2's area (377.8): results.md, "The baselines on the other scenes".
# The frontier observation (env_kwargs frontier: true) there: 504.5 / 352.8 over 3 seeds, level; off.
# The open room's weight average (WeightAverage 0.998 deployed) does not carry here: behind the
# same runs' trained weights on its layouts 1000-1029 (340.5 against 345.2 area over 3 seeds; session 27).
SearchCoverage-MultiRoom-v0:
  <<: *cpu
  n_timesteps: !!float 4e4
  callback:
    - sb3_pointcloud.callbacks.ResumableCheckpoint:
        save_freq: 10000
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=800.0, net_arch=[256], features_extractor_kwargs=dict(arch='Cs64h4', k=20, embed_dim=32, block_dims=(64,), attn_dim=64, egocentric=True, raster_size=27), optimizer_kwargs=dict(eps=1.5e-4))"

# The paper's baseline-study preset: 20,000 episodes x 65 steps, epsilon 1 -> 0 over 200k
# steps (0.1538 of 1.3M), learning from step 15k, C51 on [0, 415], Cs256s128h8 with K = 32,
# Hessel et al.'s other settings. Select it with `--env SearchCoverage-v0 --conf-file` pointing
# at a copy keyed by the env id, or take its values with -params.
paper-SearchCoverage-v0: &paper
  policy: 'PointCloudPolicy'
  n_timesteps: !!float 1.3e6
  env_wrapper:
    - sb3_pointcloud.wrappers.CollisionFreeWrapper:
        on_illegal: collide
  learning_rate: !!float 6.25e-5
  buffer_size: 1000000
  learning_starts: 15000
  batch_size: 32
  gamma: 0.99
  train_freq: 1
  target_update_interval: 8000
  exploration_fraction: 0.1538
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.0
  n_steps: 3
  prioritized: true
  replay_buffer_kwargs: "dict(alpha=0.5, beta=0.4, beta_final=1.0)"
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[512], features_extractor_kwargs=dict(arch='Cs256s128h8', k=32), optimizer_kwargs=dict(eps=1.5e-4))"

# The architecture study: 5,000 episodes x 65 steps (325k steps), epsilon over 200k steps.
paper-arch-SearchCoverage-v0:
  <<: *paper
  n_timesteps: !!float 3.25e5
  exploration_fraction: 0.6154
