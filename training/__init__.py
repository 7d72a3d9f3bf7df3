"""Training side of GNet: data loaders, the model, the training loop and evaluation.

Imports torch and PyTorch Geometric; the service never imports this package.
"""
