"""
The experiments CLI: ``python -m sb3_clwpo.experiments {train,sweep,table,plot} ...``.

- ``train``: one run (algorithm x task x seed) for a number of team episodes, into its run folder;
- ``sweep``: algorithms x tasks x seeds from a sweep file (``protocols/paper.yml``, ``protocols/cpu.yml``),
  resumable;
- ``table``: the paper's Table 1 (mean episode steps at episode marks), IQM and time-to-target from run folders;
- ``plot``: Fig. 2 (team return vs episodes) and Fig. 5-style ablation panels.

Algorithms are registered in ``registry.ALGOS``; hyperparameters live in ``hyperparams/<algo>.yml``.
"""
