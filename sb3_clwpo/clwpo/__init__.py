from sb3_clwpo.clwpo.clwpo import CLWPO
from sb3_clwpo.clwpo.policies import CLWPOPolicy, CnnPolicy, MlpPolicy

__all__ = ["CLWPO", "CLWPOPolicy", "CnnPolicy", "MlpPolicy"]
