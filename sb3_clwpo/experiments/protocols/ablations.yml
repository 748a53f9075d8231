# Fig. 5 on a CPU budget: CLWPO's ablations on pistonball_6, the paper's ablation task, at the `cpu`
# protocol's settings (hyperparams/clwpo.yml), each arm changing one thing from the default CLWPO:
#   (a) sequence length T: 8, 16 (default), 32          clwpo_seq_len_8, clwpo, clwpo_seq_len_32
#   (b) initial rollout length k: 2, 5 (default), 10    clwpo_k_2, clwpo, clwpo_k_10
#   (c) policy learning: HPO (default), imagination only, MASAC only   clwpo, clwpo_image, clwpo_masac
#   (d) representation: CVB (default), pixel reconstruction            clwpo, clwpo_rec_obs
#
#     python -m sb3_clwpo.experiments sweep ablations --log-folder benchmarks/results/ablations
#     python -m sb3_clwpo.experiments table --log-folder benchmarks/results/ablations --at 100,200,300
#     python -m sb3_clwpo.experiments plot --log-folder benchmarks/results/ablations --out benchmarks/results/ablations
#
# Size: 8 arms x 2 seeds x 300 team episodes = 16 runs. CLWPO took 1081 s for 1000 pistonball_5 episodes
# (seed 0, Intel Xeon with AMX, bf16) and its first 300 episodes are its slowest (long episodes, about
# 60% of a run's env steps): about 10-15 min per run with bf16, so about 3-4 hours in all; fp32 CPUs
# (no AVX512-BF16) take about twice that. seq_len 32 and rec_obs cost more per update, k = 2 and
# MASAC only less. 300 episodes is where the `cpu` protocol's runs separate (pistonball_5's 31-step
# target fell at episodes 163-255 for every algorithm that reached it), not the paper's 2K: this is a
# screen of the ablations, not a reproduction of Fig. 5's asymptotes.
episodes: 300
seeds: [0, 1]
algos: [clwpo, clwpo_seq_len_8, clwpo_seq_len_32, clwpo_k_2, clwpo_k_10, clwpo_image, clwpo_masac, clwpo_rec_obs]
tasks: [pistonball_6]
