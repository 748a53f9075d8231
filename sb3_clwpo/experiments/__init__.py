"""
The experiments: ``python -m sb3_clwpo.experiments {train,sweep,table,plot,probe,attention,actions,video} ...``.

The command line is ``__main__``; the rest is in four rooms:

- ``runs``: one training (``train``), a sweep of them (``sweep``, its ``jobs``, the ``local_backend`` and the
  ``ray_backend``), the run folder layout (``folders``), checkpoints, stop requests, the hyperparameters
  (``config``) and the algorithms' registry (``registry``);
- ``results``: the paper's Table 1, IQM and time to target (``table``, ``iqm``), Fig. 2 and the ablation panels
  (``plot``), and the paper's numbers (``paper``);
- ``figures``: attention maps, action strips and videos of a trained model, and their shared ``rendering``;
- ``probe``: what a trained model sees: its play, the game state, the report and the return ceiling.

Hyperparameters live in ``hyperparams/<algo>.yml``, sweep files in ``protocols/<name>.yml``.
"""
