"""Training the shipped window/door segmentation model (torch, an optional extra).

The data it trains on are in :mod:`facadex.datasets` (numpy, importable without torch);
:mod:`facadex.training.augment` and :mod:`facadex.training.card` need no torch either; the
network and the loop import torch. Nothing outside this package imports torch.
"""
