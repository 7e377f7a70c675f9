"""Turning elevation into traversability: the geometric baseline, MTrMap generation."""
