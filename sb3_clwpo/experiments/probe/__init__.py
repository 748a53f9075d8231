"""
What a trained CLWPO or MASAC model sees: ``probe`` plays a finished run (``play``), runs its networks over
the episodes and reports how its critics track the returns, the spread of its inputs and how well they
encode the game state (``state`` reads it from the env); ``return_ceiling`` measures how high the critics'
correlation can go at all, and ``report`` formats the numbers.
"""
