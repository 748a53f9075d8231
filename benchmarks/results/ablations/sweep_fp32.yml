# The `ablations` protocol (sb3_clwpo/experiments/protocols/ablations.yml) with bf16 autocast off.
# The sweep started on 2026-12-24 on an AVX2-only AMD EPYC, where `mixed_precision: auto` means fp32,
# and its first six runs trained in fp32. 2026-12-24's CPU has AVX512-BF16, where `auto` would switch
# the remaining runs to bf16; this file keeps every arm and seed of Fig. 5 in the same precision.
#
#     cd /work/sweep   # the worktree pinned at f64fe31
#     python -m sb3_clwpo.experiments sweep benchmarks/results/ablations/sweep_fp32.yml \
#         --log-folder benchmarks/results/ablations
episodes: 300
seeds: [0, 1]
hyperparams:
  mixed_precision: false
algos: [clwpo, clwpo_seq_len_8, clwpo_seq_len_32, clwpo_k_2, clwpo_k_10, clwpo_image, clwpo_masac, clwpo_rec_obs]
tasks: [pistonball_6]
