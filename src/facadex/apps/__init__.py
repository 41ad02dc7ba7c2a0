"""Applications built on the library: the demo and the accuracy benchmark (render a synthetic
street, reconstruct it with the pipeline, score it against the truth)."""
