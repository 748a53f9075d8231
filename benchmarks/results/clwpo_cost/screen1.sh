#!/usr/bin/env bash
# Screen 1 of the CLWPO-cost question: the attention critic (the new default, linear in the team) against the joint
# critic of before, CLWPO on pistonball_5 seeds 0-2, 200 episodes. The joint critic's runs are the committed
# benchmarks/results/archive/clwpo_speed_screen/10_default_bf16_s36 (the same code otherwise; same seed, same run).
# Run from the repository root; one training at a time.
set -euo pipefail
for seed in 0 1 2; do
    python -m sb3_clwpo.experiments train --algo clwpo --task pistonball_5 --seed "$seed" --episodes 200 \
        --log-folder benchmarks/results/clwpo_cost/1_attention_critic --no-progress-bar
done
