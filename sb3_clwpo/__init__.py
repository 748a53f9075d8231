import os

from sb3_clwpo.clwpo import CLWPO
from sb3_clwpo.common.env_util import make_vec_env
from sb3_clwpo.common.evaluation import TeamEvalCallback, evaluate_team_policy
from sb3_clwpo.common.vec_env import MultiAgentVecEnv
from sb3_clwpo.mamba import MAMBA
from sb3_clwpo.mappo import MAPPO
from sb3_clwpo.masac import MASAC

# Read version from file
version_file = os.path.join(os.path.dirname(__file__), "version.txt")
with open(version_file) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = ["CLWPO", "MAMBA", "MAPPO", "MASAC", "MultiAgentVecEnv", "TeamEvalCallback", "evaluate_team_policy", "make_vec_env"]
