from sb3_clwpo.masac.masac import MASAC
from sb3_clwpo.masac.policies import CnnPolicy, MASACPolicy, MlpPolicy

__all__ = ["MASAC", "CnnPolicy", "MASACPolicy", "MlpPolicy"]
