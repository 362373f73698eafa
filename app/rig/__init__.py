"""Rig mode: the simulation's controller on a camera and an arm (real or simulated), safely.

devices.py (cameras and robots), safety.py (limits, workspace box, the stop log), loop.py (the
control loop), proc.py (the loop in its own process, the watchdog), link.py (what the two
processes share without a lock), config.py (what a preset needs to run a rig), page.py and
serve.py (the dashboard and the ``handeye-dashboard rig`` command).
"""
