"""Applications built on the library: the demo, the accuracy benchmark and the real-façade
benchmark (run the whole pipeline, score it against the truth)."""
