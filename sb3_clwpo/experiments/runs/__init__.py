"""
Running experiments: ``train`` runs one algorithm on one task and seed into its run folder (``folders`` says
what it holds), with checkpoints (``checkpoint``) and clean stops on SIGTERM (``stop_request``);
``sweep`` turns a protocol into ``jobs`` and hands them to a backend (``local_backend`` on this machine,
``ray_backend`` on a Ray cluster). The hyperparameters come from ``config`` (the YAMLs and their overrides)
and the algorithms from ``registry``; ``parameter_sharing`` builds SB3's single-agent reference on
SuperSuit's pipeline, and ``progress`` draws the episode progress bar.
"""
