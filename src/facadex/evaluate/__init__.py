"""Scores: FRDS as the paper defines it, ground-truth metrics, cross-view agreement."""
