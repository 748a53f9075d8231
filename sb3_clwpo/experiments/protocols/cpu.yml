# A protocol that fits the 2-core CPU machines: the paper's four tasks, 3 seeds, CLWPO, the paper's baselines
# (MASAC, MAPPO, MAMBA) and SB3 PPO with parameter sharing (the outside reference), each at its default settings
# (hyperparams/<algo>.yml).
#
#     python -m sb3_clwpo.experiments sweep cpu --log-folder benchmarks/results/cpu
#     python -m sb3_clwpo.experiments table --log-folder benchmarks/results/cpu --at 100,250,500,1000
#
# 1000 episodes per run on pistonball and cooperative pong: the paper's first Table 1 mark, so the table has the
# paper's numbers beside ours, and what the `cpu_pilot` protocol's timings allow: tens of minutes per pistonball_5
# run, hours for CLWPO on cooperative pong, whose episodes grow to 900 steps with skill (`train` checkpoints every
# 15 minutes, and a cut-off run resumes). Pursuit's episodes last its 500 cycles unless all 20 evaders are caught
# (the paper's methods never do), so its runs stop at 100 episodes, the same for every algorithm: about 45 minutes
# for CLWPO at its 110 agent-steps/s. MAMBA's groups run below the reference's sizes, which take about 35 hours per
# 1000 pistonball_5 episodes here (the `paper` protocol keeps them): 8 windows of 20 steps, imagination from 64 of
# their 160 states, one update (one world-model step) per two finished team episodes (docs/experiments.md,
# "MAMBA's CPU sizes").
episodes: 1000
seeds: [0, 1, 2]
groups:
  - algos: [clwpo, masac, ppo, mappo]
    tasks: [pistonball_5, cooperative_pong, pistonball_6]
  - algos: [mamba]
    tasks: [pistonball_5, cooperative_pong, pistonball_6]
    hyperparams: &mamba_cpu_sizes
      batch_size: 8
      seq_len: 20
      imagination_batch_size: 64
      train_freq: [2, episode]
      gradient_steps: 1
      world_model_gradient_steps: 1
  - algos: [clwpo, masac, ppo, mappo]
    tasks: [pursuit]
    episodes: 100
  - algos: [mamba]
    tasks: [pursuit]
    episodes: 100
    hyperparams: *mamba_cpu_sizes
