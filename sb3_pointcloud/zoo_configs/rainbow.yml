# Rainbow (the paper's agent) for rl_zoo3: `python -m sb3_pointcloud train --algo rainbow --env ...`
# Keys are env ids, or `<preset>-<env id>` for `--preset <preset>`. `policy` must be a string (the
# zoo reads YAML with safe_load); string policy_kwargs are eval'd by the zoo, where CPU_PRESET is
# sb3_pointcloud.extractor.CPU_PRESET. Every figure named here is in docs/results.md.

# The shipped default (the CPU preset): 353.2 / area 301.1 over 5 seeds on the protocol ("Headline").
SearchCoverage-v0: &cpu
  policy: 'PointCloudPolicy'
  n_timesteps: !!float 5e4  # 40k: 347.2 / 296.4; 50k with the average below: 350.5 / 301.0 (layouts 1000-1029)
  # The episode memory (trail, time left); the zoo replaces this whole dict when --env-kwargs is given.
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
    - sb3_pointcloud.callbacks.WeightAverage:  # deploys the average of the last ~500 updates' weights
        decays: [0.998]
        deploy: 0.998
  learning_rate: !!float 2.5e-4
  buffer_size: 100000
  learning_starts: 5000
  batch_size: 32
  gamma: 0.95  # 0.9 and 0.99: "Tried, not adopted"
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.5
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.0
  n_steps: 3
  prioritized: true
  # side_fraction 0: collisions stay out of C51's batches; time limits are terminals (the time left is observed).
  replay_buffer_kwargs: "dict(alpha=0.5, beta=0.4, beta_final=1.0, side_fraction=0.0, handle_timeout_termination=False)"
  aux_gain_coef: 1.0  # the gain head; 0 is plain TD ("Reading the cloud")
  aux_gain_labels: 'peek'  # simulator-only labels, training only; 'reward' needs no simulator
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET, raster_size=27), optimizer_kwargs=dict(eps=1.5e-4))"  # raster_size 27: the bird's-eye grid beside the point network

SearchCoverage-Clutter-v0:  # 346.4 / 295.0 over 3 seeds on Clutter's protocol ("Other scenes")
  <<: *cpu

# MultiRoom keeps what it was measured with: 40k steps, the final weights (511.4 / 355.5 over 3 seeds).
SearchCoverage-MultiRoom-v0:
  <<: *cpu
  n_timesteps: !!float 4e4
  callback:
    - sb3_pointcloud.callbacks.ResumableCheckpoint:
        save_freq: 10000
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=800.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET, arch='Cs64h4', raster_size=27), optimizer_kwargs=dict(eps=1.5e-4))"

# Ablations of the default, as named variants (`--preset NAME`): each is a row of docs/results.md's
# "Tried, not adopted" table, rerun by `train --algo rainbow --env SearchCoverage-v0 --preset NAME`.
plain-td-SearchCoverage-v0:  # no gain head: the paper's plain TD
  <<: *cpu
  aux_gain_coef: 0.0
reward-labels-SearchCoverage-v0:  # the gain head on the taken action's reward: no simulator labels
  <<: *cpu
  aux_gain_labels: 'reward'
bootstrap-timeouts-SearchCoverage-v0:  # time limits bootstrap (SB3's default)
  <<: *cpu
  replay_buffer_kwargs: "dict(alpha=0.5, beta=0.4, beta_final=1.0, side_fraction=0.0)"
no-raster-SearchCoverage-v0:  # the point network alone
  <<: *cpu
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET), optimizer_kwargs=dict(eps=1.5e-4))"
raster-alone-SearchCoverage-v0:  # the raster without the point network
  <<: *cpu
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET, raster_size=27, point_net=False), optimizer_kwargs=dict(eps=1.5e-4))"
frontier-obs-SearchCoverage-v0:  # the map's unknown edge as points in the observation
  <<: *cpu
  env_kwargs: {max_episode_steps: 100, trail: true, time_feature: true, time_horizon: 100, frontier: true}
gain-coef-4-SearchCoverage-v0:
  <<: *cpu
  aux_gain_coef: 4.0
gamma-0.9-SearchCoverage-v0:
  <<: *cpu
  gamma: 0.9
lr-5e-4-SearchCoverage-v0:
  <<: *cpu
  learning_rate: !!float 5e-4
n-step-1-SearchCoverage-v0:
  <<: *cpu
  n_steps: 1
n-step-20-SearchCoverage-v0:
  <<: *cpu
  n_steps: 20
tf2-30k-SearchCoverage-v0:  # twice the replay ratio at about the default's CPU
  <<: *cpu
  n_timesteps: !!float 3e4
  train_freq: 2
lean-SearchCoverage-v0:  # issue 46's cheaper candidate: tf2-30k's 8 samples a step in batches of 16, no double Q
  <<: *cpu
  n_timesteps: !!float 3e4
  train_freq: 2
  batch_size: 16
  double_q: false
single-q-SearchCoverage-v0:  # the target net picks the bootstrap action too (C51's target), one forward less an update
  <<: *cpu
  double_q: false
block-32-SearchCoverage-v0:  # the embedding block 32 wide instead of 64: 0.78x the update's CPU
  <<: *cpu
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET, raster_size=27, block_dims=(32,)), optimizer_kwargs=dict(eps=1.5e-4))"
# fast: single-q and block-32 at once, 0.70-0.74x the default's CPU a seed in one run, about 3
# points of area lower over 5 seeds (docs/results.md, "Speed"). `make train PRESET=fast OUT=runs/fast`.
fast-SearchCoverage-v0:
  <<: *cpu
  double_q: false
  policy_kwargs: "dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET, raster_size=27, block_dims=(32,)), optimizer_kwargs=dict(eps=1.5e-4))"
ef20-SearchCoverage-v0:  # epsilon at 0 by 10k steps
  <<: *cpu
  exploration_fraction: 0.2
ef80-SearchCoverage-v0:  # epsilon at 0 by 40k steps
  <<: *cpu
  exploration_fraction: 0.8
average-0.9995-SearchCoverage-v0:  # a longer weight average deployed
  <<: *cpu
  callback:
    - sb3_pointcloud.callbacks.ResumableCheckpoint:
        save_freq: 10000
    - sb3_pointcloud.callbacks.WeightAverage:
        decays: [0.9995]
        deploy: 0.9995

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
