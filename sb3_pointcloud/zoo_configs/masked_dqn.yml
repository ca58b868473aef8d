# MaskedDQN for rl_zoo3 (double DQN, dueling head, collision-free exploration).
SearchCoverage-v0: &cpu
  policy: 'PointCloudPolicy'
  n_timesteps: !!float 1.5e5
  # Episodes as long as the evaluation's (the registered id's TimeLimit is the paper's 65). The zoo
  # replaces this whole dict when --env-kwargs is given, so add max_episode_steps:100 there too.
  env_kwargs:
    max_episode_steps: 100
  env_wrapper:
    - sb3_pointcloud.wrappers.CollisionFreeWrapper:
        on_illegal: collide
  callback:  # model + replay buffer, atomically, for -i after a kill
    - sb3_pointcloud.callbacks.ResumableCheckpoint:
        save_freq: 10000
  learning_rate: !!float 2.5e-4
  buffer_size: 100000
  learning_starts: 5000
  batch_size: 32
  gamma: 0.99
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.5
  exploration_final_eps: 0.01
  n_steps: 3
  policy_kwargs: "dict(net_arch=[256], features_extractor_kwargs=dict(CPU_PRESET))"

SearchCoverage-Clutter-v0: *cpu
SearchCoverage-MultiRoom-v0: *cpu
