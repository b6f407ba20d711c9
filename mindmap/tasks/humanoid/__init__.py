"""GR1 humanoid tasks (drill_in_box, stick_in_bin): the robot (gr1.py), scene objects (objects.py), expert blocks
(expert.py)."""
