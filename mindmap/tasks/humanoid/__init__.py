"""GR1 humanoid tasks (drill_in_box, stick_in_bin): shared robot setup and expert helpers in gr1.py."""
