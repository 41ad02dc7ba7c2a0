"""Training the shipped window/door segmentation model (torch, an optional extra).

Only :mod:`facadex.training.cmp` (data reading, numpy) is importable without torch; the
network, the augmentation and the loop import torch. Nothing outside this package imports
torch.
"""
