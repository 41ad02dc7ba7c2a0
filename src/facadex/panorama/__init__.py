"""Panoramas in: metadata tables and source adapters, image decoding, rectification."""
