"""Simulation: the PA10 plant, the hand camera, feature sources and the control cycle."""
