algo: ppo
task: pistonball_6
seed: 0
episodes: 1000
hyperparams:
  policy: CnnPolicy
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  learning_rate: 0.00025
  clip_range: 0.1
  ent_coef: 0.01
  vf_coef: 0.5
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
  learning_rate: 0.00025
  n_steps: 128
  batch_size: 256
  n_epochs: 4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: FloatSchedule(ConstantSchedule(val=0.1))
  clip_range_vf: null
  normalize_advantage: true
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: false
  sde_sample_freq: -1
  rollout_buffer_class: <class 'stable_baselines3.common.buffers.RolloutBuffer'>
  rollout_buffer_kwargs: {}
  target_kl: null
  tensorboard_log: null
  policy_kwargs: {}
  seed: 0
