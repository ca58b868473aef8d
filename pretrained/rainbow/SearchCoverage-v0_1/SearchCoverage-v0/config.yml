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
      - sb3_pointcloud.callbacks.WeightAverage:
          decays:
          - 0.998
          - 0.9995
          deploy: 0.998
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
    - 50000.0
  - - policy
    - PointCloudPolicy
  - - policy_kwargs
    - features_extractor_kwargs:
        arch: Cs32h4
        attn_dim: 64
        block_dims: !!python/tuple
        - 64
        egocentric: true
        embed_dim: 32
        k: 20
        raster_size: 27
      n_atoms: 51
      net_arch:
      - 256
      optimizer_kwargs:
        eps: 0.00015
      v_max: 415.0
      v_min: 0.0
  - - prioritized
    - true
  - - replay_buffer_kwargs
    - alpha: 0.5
      beta: 0.4
      beta_final: 1.0
      handle_timeout_termination: false
      side_fraction: 0.0
  - - target_update_interval
    - 2000
  - - train_freq
    - 4
