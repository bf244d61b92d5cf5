"""Simulated environments: UR5 reaching (reacher.py) and its renderer (render.py)."""
