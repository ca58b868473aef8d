!!python/object/apply:collections.OrderedDict
- - - algo
    - rainbow
  - - conf_file
    - sb3_pointcloud/zoo_configs/rainbow.yml
  - - device
    - auto
  - - env
    - SearchCoverage-v0
  - - env_kwargs
    - null
  - - eval_env_kwargs
    - null
  - - eval_episodes
    - 5
  - - eval_freq
    - 5000
  - - gym_packages
    - []
  - - hyperparams
    - aux_gain_coef: 1.0
      aux_gain_labels: peek
      callback:
      - sb3_pointcloud.callbacks.ResumableCheckpoint:
          save_freq: 10000
      - sb3_pointcloud.callbacks.WeightAverage:
          decays:
          - 0.998
          - 0.9995
      policy_kwargs:
        features_extractor_kwargs:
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
      replay_buffer_kwargs:
        alpha: 0.5
        beta: 0.4
        beta_final: 1.0
        handle_timeout_termination: false
        side_fraction: 0.0
  - - log_folder
    - logs/cloud_ablation/peek_term_raster_50k/seed1
  - - log_interval
    - -1
  - - max_total_trials
    - null
  - - n_eval_envs
    - 1
  - - n_evaluations
    - null
  - - n_jobs
    - 1
  - - n_startup_trials
    - 10
  - - n_timesteps
    - 50000
  - - n_trials
    - 500
  - - no_optim_plots
    - false
  - - num_threads
    - 1
  - - optimization_log_path
    - null
  - - optimize_hyperparameters
    - false
  - - progress
    - false
  - - pruner
    - median
  - - sampler
    - tpe
  - - save_freq
    - 10000
  - - save_replay_buffer
    - false
  - - seed
    - 1
  - - storage
    - null
  - - study_name
    - null
  - - tensorboard_log
    - ''
  - - track
    - false
  - - trained_agent
    - ''
  - - trial_id
    - null
  - - truncate_last_trajectory
    - true
  - - uuid
    - false
  - - vec_env
    - dummy
  - - verbose
    - 1
  - - wandb_entity
    - null
  - - wandb_group
    - null
  - - wandb_project_name
    - sb3
  - - wandb_tags
    - []
