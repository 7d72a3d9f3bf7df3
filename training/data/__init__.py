"""Dataset loaders. Each produces the scene-graph contract's objects.

``maniac``   MANIAC GraphML demos (Aksoy et al. 2015): labelled keyframe sequences.
``msrc9``    MSRC-9 from the TU Dortmund raw files: one labelled graph each.
``windows``  turns labelled sequences into featurized windows with both targets.
"""

from training.data.errors import DatasetError
from training.data.labelled import LabelledSequence

__all__ = ["DatasetError", "LabelledSequence"]
