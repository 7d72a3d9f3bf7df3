"""Non-neural baselines that read the same featurized graphs as GNet.

:mod:`training.baselines.wl` is the Weisfeiler-Lehman subtree kernel with an SVM.
"""

from training.baselines.wl import WLResult, to_grakel, wl_kernels, wl_svm

__all__ = ["WLResult", "to_grakel", "wl_kernels", "wl_svm"]
