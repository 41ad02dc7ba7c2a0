"""Data sets with truth, for training and scoring detectors: the CMP Facade Database (targets
and photos), rectified synthetic façades (the evaluation splits and the training set)."""
