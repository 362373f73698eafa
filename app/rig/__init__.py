"""Rig mode: the simulation's controller on a camera and an arm (real or simulated), safely.

devices.py (cameras and robots), safety.py (limits, workspace box, the stop log), loop.py (the
control loop on its own thread, with its watchdog), page.py and serve.py (the dashboard and the
``handeye-dashboard rig`` command).
"""
