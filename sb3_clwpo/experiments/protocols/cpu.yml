# A protocol that fits the 2-core CPU machines: two tasks, 3 seeds, CLWPO, MASAC and SB3 PPO with
# parameter sharing (the outside reference), each at its default settings (hyperparams/<algo>.yml).
#
#     python -m sb3_clwpo.experiments sweep cpu --log-folder logs/cpu
#     python -m sb3_clwpo.experiments table --log-folder logs/cpu --at 100,300
#
# Episodes per run: 300, the minimum the protocol allows. Runs of 45 minutes could not be timed while
# this file was written; the lead states the measured wall-clock time per run (each run's `done` file
# and the `wall_seconds` column of its episodes.csv record it). Cooperative pong episodes last up to
# 900 steps against 125 on pistonball, so its runs take longer for the same number of episodes.
episodes: 300
seeds: [0, 1, 2]
algos: [clwpo, masac, ppo]
tasks: [pistonball_5, cooperative_pong]
