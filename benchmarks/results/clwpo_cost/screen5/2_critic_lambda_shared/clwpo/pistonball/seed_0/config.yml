algo: clwpo
task: pistonball
seed: 0
episodes: 300
hyperparams:
  policy: CnnPolicy
  batch_size: 16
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
  update_boost:
  - 4
  - 1000
  critic_lambda: 0.95
  policy_kwargs:
    share_agent_params: true
versions:
  sb3_clwpo: 0.2.0a0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  python: 3.11.7
effective_settings:
  learning_rate: 0.0003
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 16
  seq_len: 16
  tau: 0.005
  value_tau: 0.02
  gamma: 0.99
  lam: 0.95
  critic_lambda: 0.95
  train_freq: 'TrainFreq(frequency=4, unit=<TrainFrequencyUnit.STEP: ''step''>)'
  gradient_steps: 1
  update_boost:
  - 4.0
  - 1000
  rollout_length: adaptive
  rollout_k: 5
  imagination_batch_size: 64
  n_imagined: 5
  model_free_weight: 1.0
  imagination: true
  kl_scale: 1.0
  vae_kl_scale: 0.1
  free_nats: 1.0
  kl_balance: 0.8
  contrastive_temperature: 0.1
  variance_weight: 1.0
  error_decay: 0.99
  critic_representation_weight: 1.0
  ent_coef: auto
  ent_coef_learning_rate: 0.003
  target_entropy: auto
  action_noise: null
  replay_buffer_class: <class 'sb3_clwpo.common.buffers.MultiAgentSequenceReplayBuffer'>
  replay_buffer_kwargs:
    n_agents: 20
    seq_len: 16
  mixed_precision: auto
  tensorboard_log: null
  policy_kwargs:
    contrastive: true
    world_model_lr: 0.0003
    critic_type: attention
    share_agent_params: true
    n_agents: 20
    mixed_precision: false
  seed: 0
