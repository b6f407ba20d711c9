"""Panda arm tasks (wrist camera): cube_stacking, mug_in_drawer; shared Panda setup in panda.py."""
