!!python/object/apply:collections.OrderedDict
- - - aux_gain_coef
    - 1.0
  - - aux_gain_labels
    - peek
  - - batch_size
    - 32
  - - buffer_size
    - 100000
  - - callback
    - - sb3_pointcloud.callbacks.ResumableCheckpoint:
          save_freq: 10000
  - - env_kwargs
    - max_episode_steps: 100
      time_feature: true
      time_horizon: 100
      trail: true
  - - env_wrapper
    - - sb3_pointcloud.wrappers.CollisionFreeWrapper:
          on_illegal: collide
  - - exploration_final_eps
    - 0.0
  - - exploration_fraction
    - 0.5
  - - exploration_initial_eps
    - 1.0
  - - gamma
    - 0.95
  - - gradient_steps
    - 1
  - - learning_rate
    - 0.00025
  - - learning_starts
    - 5000
  - - n_steps
    - 3
  - - n_timesteps
    - 40000.0
  - - policy
    - PointCloudPolicy
  - - policy_kwargs
    - dict(n_atoms=51, v_min=0.0, v_max=415.0, net_arch=[256], features_extractor_kwargs=dict(arch='Cs32h4',
      k=20, embed_dim=32, block_dims=(64,), attn_dim=64, egocentric=True), optimizer_kwargs=dict(eps=1.5e-4))
  - - prioritized
    - true
  - - replay_buffer_kwargs
    - dict(alpha=0.5, beta=0.4, beta_final=1.0, side_fraction=0.0, handle_timeout_termination=False)
  - - target_update_interval
    - 2000
  - - train_freq
    - 4
