"""Networks: the gradient encoding both share, the UniTraT teacher, the MultiTCNN student."""

from mtrmap.models.encoding import GradientEncoding
from mtrmap.models.unitrat import UniTraT, UniTraTConfig

__all__ = ["GradientEncoding", "UniTraT", "UniTraTConfig"]
