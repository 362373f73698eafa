"""Devices made to misbehave, for the rig's process tests (imported by the loop's child process,
so kept light: no pytest). A trigger is a file: while it exists, the device misbehaves."""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from app.rig.link import Link
from app.rig.proc import open_devices

HANG_S = 10.0


def _hang_while(trigger: str) -> None:
    """Hang for HANG_S once the trigger file exists (bounded: the test's child ends anyway)."""
    if os.path.exists(trigger):
        time.sleep(HANG_S)


class _HangingCamera:
    def __init__(self, inner, trigger: str):
        self.inner, self.trigger = inner, trigger

    def read(self):
        _hang_while(self.trigger)
        return self.inner.read()

    def true_px(self):
        return self.inner.true_px()

    def close(self):
        self.inner.close()


class _HangingRobot:
    def __init__(self, inner, trigger: str):
        self.inner, self.trigger = inner, trigger

    def position(self):
        return self.inner.position()

    def speed(self, v):
        _hang_while(self.trigger)
        self.inner.speed(v)

    def stop(self):
        self.inner.stop()

    def tick(self, elapsed_s):
        self.inner.tick(elapsed_s)

    def close(self):
        self.inner.close()


def hanging_camera(trigger: str, preset, link, camera, robot):
    """The usual devices, with a camera whose read() hangs while ``trigger`` exists."""
    cam, bot = open_devices(preset, link, camera, robot)
    return _HangingCamera(cam, trigger), bot


def hanging_robot(trigger: str, preset, link, camera, robot):
    """The usual devices, with a robot whose speed() call hangs while ``trigger`` exists."""
    cam, bot = open_devices(preset, link, camera, robot)
    bot = _HangingRobot(bot, trigger)
    cam.robot = bot
    return cam, bot


def command_forever(block, v_mm_s: tuple[float, float, float], period_s: float) -> None:
    """A stand-in loop process: renews a constant speed command every period until killed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    link = Link(block)
    end = time.monotonic() + 60.0  # bounded even if nobody kills it
    while time.monotonic() < end:
        link.send_command(np.asarray(v_mm_s))
        time.sleep(period_s)
