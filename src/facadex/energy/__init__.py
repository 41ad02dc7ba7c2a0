"""Use of the results: WWR tables and energy-model export."""
