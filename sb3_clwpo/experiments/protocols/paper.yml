# The paper's protocol: 2000 team episodes, 5 seeds, its four tasks; Table 1 reads the marks 1K and 2K,
# Fig. 2 the returns, Fig. 5 the ablations.
#
#     python -m sb3_clwpo.experiments sweep paper --log-folder logs/paper
#
# Each algorithm uses its hyperparams/<algo>.yml entry for the task.
episodes: 2000
seeds: [0, 1, 2, 3, 4]
groups:
  - algos: [clwpo, masac, mappo, mamba]
    tasks: [cooperative_pong, pistonball_5, pistonball_6, pursuit]
  # Fig. 5: CLWPO without its contrastive representation (reconstructs observations), with a fixed
  # rollout length instead of the adaptive one, and trained on imagined returns only.
  - algos: [clwpo_rec_obs, clwpo_fixed_roll, clwpo_image]
    tasks: [cooperative_pong, pistonball_5, pistonball_6, pursuit]
  # Fig. 5's other arms, on its task: sequence lengths, initial rollout lengths k, MASAC only.
  - algos: [clwpo_seq_len_8, clwpo_seq_len_32, clwpo_k_2, clwpo_k_10, clwpo_masac]
    tasks: [pistonball_6]
