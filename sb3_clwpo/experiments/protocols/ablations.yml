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
# Size: 8 arms x 2 seeds x 300 team episodes = 16 runs. The default arm's seed 0 took 606 s of training (73272 env
# steps; AMD EPYC, AVX2 only, fp32, 2 threads, session 33); on an AMD EPYC with AVX512-BF16, still in fp32, its seed
# 1 took 266 s, the other CLWPO arms' seed-1 runs 257-760 s, imagination only 807 s (its episodes stay long) and
# rec_obs 66 min (long episodes and the pixel decoder), each run's wall-clock with pauses for other work: about 2
# hours for the eight seed-1 runs there, more on an AVX2 CPU. bf16 runs faster but changes the numerics, so
# benchmarks/results/ablations ran every arm in fp32. 300 episodes is where the `cpu` protocol's runs separate
# (pistonball_5's 31-step target fell at episodes 68-255 for every algorithm that reached it), not the paper's 2K:
# this is a screen of the ablations, not a reproduction of Fig. 5's asymptotes.
episodes: 300
seeds: [0, 1]
algos: [clwpo, clwpo_seq_len_8, clwpo_seq_len_32, clwpo_k_2, clwpo_k_10, clwpo_image, clwpo_masac, clwpo_rec_obs]
tasks: [pistonball_6]
