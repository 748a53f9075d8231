"""
Results from run folders: ``table`` writes the paper's Table 1 (mean episode steps at episode marks), the IQM
with its interval (``iqm``) and the time to target; ``plot`` draws Fig. 2 (team return against episodes and
against wall-clock seconds) and the Fig. 5-style ablation panels; ``paper`` holds the paper's own numbers
and the tasks' labels and order.
"""
