"""
Figures of a trained model at play: ``attention`` (where the encoder looks), ``action_strip`` (what each
agent does over an episode) and ``video`` (an annotated GIF or MP4); ``rendering`` loads the run, builds its
env and plays it for all three.
"""
