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
# 300 episodes, not the paper's 2K: where the `cpu` protocol's runs separate, so this screens the ablations
# rather than reproducing Fig. 5's asymptotes. 8 arms x 2 seeds = 16 runs, every arm in fp32 (bf16 is faster
# but changes the numerics).
episodes: 300
seeds: [0, 1]
algos: [clwpo, clwpo_seq_len_8, clwpo_seq_len_32, clwpo_k_2, clwpo_k_10, clwpo_image, clwpo_masac, clwpo_rec_obs]
tasks: [pistonball_6]
