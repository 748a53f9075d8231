# A protocol that fits the 2-core CPU machines: two tasks, 3 seeds, CLWPO, the paper's baselines (MASAC,
# MAPPO, MAMBA) and SB3 PPO with parameter sharing (the outside reference), each at its default settings
# (hyperparams/<algo>.yml).
#
#     python -m sb3_clwpo.experiments sweep cpu --log-folder benchmarks/results/cpu
#     python -m sb3_clwpo.experiments table --log-folder benchmarks/results/cpu --at 250,500,1000
#
# Episodes per run: 1000, the paper's first Table 1 mark, so the table has the paper's numbers beside
# ours. The number comes from the `cpu_pilot` protocol (300 episodes, seed 0, committed in
# benchmarks/results/cpu_pilot): the slowest run, MASAC on pistonball_5, took 836 s for 300 episodes
# and 2.3 s per episode over its last 100, so 1000 episodes take about 41 minutes; CLWPO about 31,
# PPO about 8. Cooperative pong episodes grow with skill (up to 900 steps against 125 on pistonball):
# its pilot runs took 1.0-1.8 s per episode at the end, so 1000 episodes fit in about 45 minutes while
# the mean episode stays under about 150 steps, and take longer when a policy plays that well.
# Measured at 1000 episodes (seed 0, benchmarks/results/cpu): MASAC 2150 s, CLWPO 972 s, PPO 305 s on
# pistonball_5; CLWPO 1396 s on cooperative_pong (bf16), 2779 s in fp32 (AVX2-only EPYC) at one update per four
# env steps. At pong's current setting (one update per env step, hyperparams/clwpo.yml) its 300-episode screen took
# 2409 s in fp32, so 1000 episodes were expected to take about 3.7 hours; its three runs took 13696-18862 s (3.8-5.2 h
# with pauses; its policies' episodes grow to 900 steps): `train` checkpoints every 15 minutes and a cut-off run
# resumes. MAPPO (hyperparams/mappo.yml's PPO-style epochs) took 400-516 s per 1000 pistonball_5 episodes in fp32,
# 797-820 s per 1000 cooperative_pong episodes.
# MAMBA at the reference's sizes (40 windows of 50 steps, imagination from all 2000 of their states) takes 127 s
# per update in fp32 here (benchmarks/results/mamba_update_sizes.txt), about 35 hours per 1000 pistonball_5
# episodes at one update per episode, so this protocol sizes it down (its group below; the paper protocol keeps the
# reference's sizes): 8 windows of 20 steps, imagination from 64 of their 160 states (horizon 15 and 5 PPO epochs
# as the reference), one update per two finished team episodes: 5.7-6.8 s per pistonball_5 update, so about 50
# minutes of updates per 1000 episodes (an estimate until a run has been timed).
episodes: 1000
seeds: [0, 1, 2]
groups:
  - algos: [clwpo, masac, ppo, mappo]
    tasks: [pistonball_5, cooperative_pong]
  - algos: [mamba]
    tasks: [pistonball_5, cooperative_pong]
    hyperparams:
      batch_size: 8
      seq_len: 20
      imagination_batch_size: 64
      train_freq: [2, episode]
