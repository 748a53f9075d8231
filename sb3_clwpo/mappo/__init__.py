from sb3_clwpo.mappo.buffers import MultiAgentRolloutBuffer
from sb3_clwpo.mappo.mappo import MAPPO
from sb3_clwpo.mappo.policies import CnnPolicy, MAPPOPolicy, MlpPolicy
from sb3_clwpo.mappo.value_norm import ValueNorm

__all__ = ["MAPPO", "CnnPolicy", "MAPPOPolicy", "MlpPolicy", "MultiAgentRolloutBuffer", "ValueNorm"]
