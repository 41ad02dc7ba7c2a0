"""Energy simulation of LOD3 models: shells, storey zones, EnergyPlus runs, before/after studies, WWR exports."""
