"""Elevation maps as a robot's sensors make them: what a lidar sees and what it leaves unknown."""
