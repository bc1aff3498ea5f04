"""Simulation of a platoon (numpy): vehicle models, sensors, the batch controller, metrics."""
