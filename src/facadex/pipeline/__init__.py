"""One building as a pure step, the batch runner and its schedulers."""
