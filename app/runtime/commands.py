"""The runner's commands, for any thread: each only writes the mailbox the simulation thread
takes between two steps (:class:`~app.runtime.runner.Runner` owns everything else)."""

from __future__ import annotations

from handeye_core.params import ControllerParams, Preset
from handeye_core.session import Session

from app.runtime.mailbox import Mailbox, Pin
from app.runtime.views import Event


class RunnerCommands:
    """What a GUI callback may ask of the runner (it never waits for the simulation thread)."""

    _mail: Mailbox

    def publish(self, preset: Preset, reset: bool = False, note: str = "") -> None:
        """Use ``preset`` from the next step on (continuing the run), or restart with it.

        ``note`` names a restart in the session record ("load NAME" keeps the whole preset).
        """
        self._mail.publish(preset, reset, note)

    def new_session(self, name: str = "") -> None:
        """Restart the run at t = 0 and begin a new session record from it."""
        self._mail.new_session(name)

    def load(self, preset: Preset, name: str) -> None:
        """Restart at t = 0 with a whole new preset (Load, upload) and begin a new session record
        on it, named ``name``: a session is named after the preset it was recorded on."""
        self._mail.load(preset, name)

    def play_session(self, session: Session) -> None:
        """Play ``session`` back live: restart from its start preset, apply its changes as recorded.

        The playback itself is recorded as a new session (it replays to the same rows).
        """
        self._mail.play_session(session)

    def set_compared(self, controller: ControllerParams | None, name: str = "") -> None:
        """Compare with ``controller`` (None: no comparison). Restarts both runs at t = 0.

        Restarting keeps the two runs in lockstep from the same start and noise sequence.
        """
        self._mail.set_compared(None if controller is None else (controller, name))

    def pin(self) -> None:
        """Keep the current run as the reference (replacing an earlier one) until :meth:`unpin`."""
        self._mail.pin(Pin.PIN)

    def unpin(self) -> None:
        self._mail.pin(Pin.UNPIN)

    def apply_and_restart(self) -> None:
        """Restart at t = 0 with the parameters now set, against the pinned run (pinning the
        current run first if nothing is pinned), and play."""
        self._mail.apply_and_restart()

    def play(self) -> None:
        """Run in real time x speed. A finished run restarts; a diverged one waits for Reset."""
        self._mail.set_playing(True)

    def pause(self) -> None:
        self._mail.set_playing(False)

    def reset(self) -> None:
        """Restart the scenario from t = 0 with the current parameters (keeps play/pause)."""
        self._mail.reset()

    def step_once(self) -> None:
        """Advance exactly one camera frame (pauses first)."""
        self._mail.step_once()

    def set_speed(self, speed: float) -> None:
        """Simulated seconds per wall second, clamped to [0.05, 100]."""
        self._mail.set_speed(speed)

    @property
    def playing(self) -> bool:
        return self._mail.pace()[0]

    @property
    def speed(self) -> float:
        return self._mail.pace()[1]

    def pop_events(self) -> list[Event]:
        """Events since the last call, oldest first."""
        return self._mail.pop_events()
