"""Bring-ups: the simulated graph (``sim``) and the onboard nodes on a robot (``robot``)."""
