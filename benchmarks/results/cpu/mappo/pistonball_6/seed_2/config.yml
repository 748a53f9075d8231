algo: mappo
task: pistonball_6
seed: 2
episodes: 1000
hyperparams:
  policy: CnnPolicy
  n_steps: 128
  batch_size: 64
  n_epochs: 4
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
    max_cycles: 125
  eval:
    eval_freq: 2000
    n_eval_episodes: 4
versions:
  sb3_clwpo: 0.2.0a0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  python: 3.11.7
effective_settings:
  learning_rate: 0.0005
  n_steps: 128
  batch_size: 64
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: FloatSchedule(ConstantSchedule(val=0.2))
  clip_range_vf: FloatSchedule(ConstantSchedule(val=0.2))
  normalize_advantage: true
  normalize_value: true
  huber_delta: 10.0
  ent_coef: 0.01
  vf_coef: 1.0
  max_grad_norm: 10.0
  target_kl: null
  mixed_precision: auto
  rollout_buffer_class: null
  rollout_buffer_kwargs: {}
  tensorboard_log: null
  policy_kwargs:
    n_agents: 6
    mixed_precision: false
  seed: 2
