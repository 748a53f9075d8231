algo: masac
task: cooperative_pong
seed: 0
episodes: 300
hyperparams:
  policy: CnnPolicy
  batch_size: 128
  buffer_size: 50000
  learning_starts: 5000
  env:
    n_envs: 4
    frame_stack: 2
    image_size: 64
    max_cycles: 900
  eval:
    eval_freq: 2000
    n_eval_episodes: 4
  train_freq: 4
versions:
  sb3_clwpo: 0.2.0a0
  stable_baselines3: 2.9.2
  torch: 2.13.0+cpu
  python: 3.11.7
effective_settings:
  learning_rate: 0.0003
  buffer_size: 50000
  learning_starts: 5000
  batch_size: 128
  tau: 0.005
  gamma: 0.99
  train_freq: 'TrainFreq(frequency=4, unit=<TrainFrequencyUnit.STEP: ''step''>)'
  gradient_steps: 1
  action_noise: null
  replay_buffer_class: <class 'sb3_clwpo.common.buffers.MultiAgentSequenceReplayBuffer'>
  replay_buffer_kwargs:
    n_agents: 2
    seq_len: 2
  ent_coef: auto
  target_update_interval: 1
  target_entropy: auto
  mixed_precision: auto
  tensorboard_log: null
  policy_kwargs:
    n_agents: 2
    mixed_precision: false
  seed: 0
