"""Applications built on the library: benchmarks and demos that run the whole pipeline."""
