"""
Does the contrastive term of the CVB (Eq. 7) learn on real pistonball_5 frames?

Collects a replay buffer with a random policy, then trains only the representation model and latent world
(``cvb_loss`` and the world-model optimizer, nothing else) from the same initial weights and the same
batches, once per InfoNCE variant:

- ``sample, uncentred``: the anchor is the sampled global latent ``s_t``, the inputs are only L2-normalised
  (the CVB before this probe);
- ``sample, centred`` and ``noise-free, uncentred``: one of the two changes;
- ``noise-free, centred``: the anchor is ``Posterior.policy_global`` and both inputs are centred on the batch
  mean (the CVB's default since).

It prints the InfoNCE loss (chance: ``ln(B * T)``) and the top-1 accuracy of the positives (chance:
``1 / (B * T)``) every ``--log-every`` updates, and the cosine similarity statistics of the initial
embeddings that explain the uncentred failure.

Usage::

    python benchmarks/infonce_probe.py --collect-steps 20000 --updates 200 > benchmarks/results/infonce_probe.txt
"""

import argparse
import copy
import math
import time

import numpy as np
import torch as th
import torch.nn.functional as F

from sb3_clwpo import CLWPO, make_vec_env

VARIANTS = {
    "sample, uncentred": {"noise_free_anchor": False, "center": False},
    "sample, centred": {"noise_free_anchor": False, "center": True},
    "noise-free, uncentred": {"noise_free_anchor": True, "center": False},
    "noise-free, centred": {"noise_free_anchor": True, "center": True},
}


def embedding_similarities(model: CLWPO, batch_size: int, seq_len: int) -> str:
    """Mean pairwise cosine similarity of the candidates (uncentred and centred) on one batch."""
    data = model.replay_buffer.sample(batch_size, seq_len=seq_len)
    with th.no_grad():
        posterior, _ = model.posterior(data)
        candidates = model.policy.world.contrastive_candidates(posterior.embed)
    lines = []
    for name, values in (("uncentred", candidates), ("centred", candidates - candidates.mean(0, keepdim=True))):
        unit = F.normalize(values, dim=-1)
        similarity = unit @ unit.T
        off_diagonal = similarity[~th.eye(similarity.shape[0], dtype=th.bool)]
        lines.append(f"  {name:9s} candidates: mean cosine {off_diagonal.mean():.4f}, min {off_diagonal.min():.4f}")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pistonball_5")
    parser.add_argument("--collect-steps", type=int, default=20_000, help="env timesteps of the random policy")
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--log-every", type=int, default=25)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--seq-len", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = make_vec_env(args.task, n_envs=4, seed=args.seed, frame_stack=2, image_size=64, max_cycles=125)
    model = CLWPO("CnnPolicy", env, batch_size=args.batch_size, seq_len=args.seq_len, learning_starts=10**12, seed=args.seed)
    start = time.perf_counter()
    model.learn(args.collect_steps)  # learning_starts is never reached: random actions, no updates
    n_rows = args.batch_size * args.seq_len
    print(f"{args.task}: {args.collect_steps} random-policy timesteps collected in {time.perf_counter() - start:.0f} s")
    print(
        f"batch: {args.batch_size} x {args.seq_len} = {n_rows} rows; chance: InfoNCE ln {n_rows} = {math.log(n_rows):.4f}, "
        f"accuracy {1 / n_rows:.4f}"
    )
    print("initial embeddings of one batch:")
    print(embedding_similarities(model, args.batch_size, args.seq_len))

    initial = copy.deepcopy(model.policy.state_dict())
    initial_optimizer = copy.deepcopy(model.policy.world_model_optimizer.state_dict())
    for name, options in VARIANTS.items():
        model.policy.load_state_dict(initial)
        model.policy.world_model_optimizer.load_state_dict(initial_optimizer)
        policy = model.policy
        th.manual_seed(args.seed)
        np.random.seed(args.seed)  # the buffer samples with numpy's global generator, as SB3's buffers do
        print(f"\n{name} (noise_free_anchor={options['noise_free_anchor']}, center={options['center']}):")
        print("  update | InfoNCE | accuracy | reward | kl | vae_kl")
        start = time.perf_counter()
        for update in range(args.updates + 1):
            data = model.replay_buffer.sample(args.batch_size, seq_len=args.seq_len)
            _, loss = model.world_model_loss(data, **options)
            if update % args.log_every == 0:
                print(
                    f"  {update:6d} | {loss.contrastive.item():7.4f} | {loss.contrastive_accuracy.item():8.3f} | "
                    f"{loss.reward.item():6.3f} | {loss.kl.item():6.3f} | {loss.vae_kl.item():6.2f}",
                    flush=True,
                )
            if update < args.updates:
                model._step(policy.world_model_optimizer, loss.total, "world_model/total")
        print(f"  {args.updates} updates in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
