"""The models: the networks (the trajectory U-Net, the value, inverse and forward dynamics
networks), the DDPM noise schedule they are trained and sampled with, the normaliser that scales
each dataset into their range, the checkpoint files that hold all three, and the held-out errors
of the transition models in physical units (`errors`).

    from safediff.models import Checkpoint, Models
"""

from safediff.models.checkpoint import Checkpoint, Models
from safediff.models.normaliser import Normaliser
from safediff.models.schedule import NoiseSchedule

__all__ = ["Checkpoint", "Models", "NoiseSchedule", "Normaliser"]
