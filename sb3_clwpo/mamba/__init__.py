from sb3_clwpo.mamba.mamba import MAMBA
from sb3_clwpo.mamba.policies import CnnPolicy, MAMBAPolicy, MlpPolicy

__all__ = ["MAMBA", "CnnPolicy", "MAMBAPolicy", "MlpPolicy"]
