algo: mamba
task: pistonball_5
seed: 1
episodes: 300
hyperparams:
  policy: CnnPolicy
  buffer_size: 50000
  learning_starts: 5000
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
    max_cycles: 125
  eval:
    eval_freq: 2000
    n_eval_episodes: 4
  batch_size: 32
  seq_len: 20
  imagination_batch_size: 64
  train_freq:
  - 2
  - episode
  gradient_steps: 1
  world_model_gradient_steps: 1
  horizon: 5
versions:
  sb3_clwpo: 0.2.0a0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  python: 3.11.7
effective_settings:
  learning_rate: 0.0005
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 32
  seq_len: 20
  gamma: 0.99
  lam: 0.95
  horizon: 5
  ppo_epochs: 5
  ppo_batch_size: 2000
  clip_range: 0.2
  ent_coef: 0.001
  ent_coef_decay: 0.99998
  advantage_normalization: std
  imagination_batch_size: 64
  kl_scale: 1.0
  reward_scale: 1.0
  team_reward: false
  kl_balance: 0.8
  free_nats: 0.0
  max_grad_norm: 100.0
  world_model_gradient_steps: 1
  train_freq: 'TrainFreq(frequency=2, unit=<TrainFrequencyUnit.EPISODE: ''episode''>)'
  gradient_steps: 1
  replay_buffer_class: <class 'sb3_clwpo.common.buffers.MultiAgentSequenceReplayBuffer'>
  replay_buffer_kwargs:
    n_agents: 5
    seq_len: 20
  mixed_precision: auto
  tensorboard_log: null
  policy_kwargs:
    world_model_lr: 0.0002
    n_agents: 5
    mixed_precision: false
  seed: 1
