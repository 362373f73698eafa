"""Run controls (status, play / pause / step / reset, speed) and the set-up tab.

The set-up tab (scenario, disturbance, robot, camera pose) is generated from the preset models like
the gains. Every change applies at the next frame, the scenario kind too (its target at the current
t); the noise seed restarts the run, as it only defines a start.
"""

from __future__ import annotations

import viser

from handeye_core import params as P
from handeye_core.params import Preset
from handeye_core.status import COMPLETED, RunStatus

from app.gui.widgets.controls import Control, add_control
from app.runtime.editor import PresetEditor
from app.runtime.prepare import Preparation
from app.runtime.runner import SPEEDS, Runner, RunView

RUN_BUTTONS = ("Play", "Pause", "Step", "Reset")
ARM_ONLY = ("arm.joint_speed_limit_deg_s", "arm.damping")  # fields used by arm kinematics only
#: The dynamic arm's keys ([mujoco], from its model), shown with robot.kinematics = "mujoco" only.
MUJOCO_ONLY = tuple(f"mujoco.{name}" for name in P.MujocoParams.model_fields)
#: Their labels say they are MuJoCo's (a bare "timestep" reads as sim.dt_s); unit from the model.
MUJOCO_LABELS = {"timestep_s": "MuJoCo timestep (s)", "servo_bandwidth_hz": "servo bandwidth (Hz)",
                 "servo_delay_s": "servo delay (s)"}


def speed_label(speed: float) -> str:
    return f"x{speed:g}"


class RunPanel:
    """Status line, the run buttons and the speed choice (not part of a preset)."""

    def __init__(self, gui: viser.GuiApi, runner: Runner, preparation: Preparation | None = None):
        self.runner = runner
        self.preparation = preparation
        self._view: RunView | None = None
        self._prep_shown = ""
        self.status = gui.add_markdown("t = 0.0 s · paused")
        # The first start compiles the kernel (app/runtime/prepare.py): its progress shows here.
        self.progress = gui.add_progress_bar(0.0, animated=True, visible=preparation is not None)
        # No hints on these: a tooltip here covered the status line above.
        self.buttons = gui.add_button_group("Run", RUN_BUTTONS)
        # Hints below the status line: their tooltips open over the controls, not over it.
        self.speed = gui.add_dropdown("Speed", tuple(speed_label(s) for s in SPEEDS),
                                      initial_value=speed_label(runner.speed),
                                      hint="simulated seconds per wall second. Play / Pause run "
                                           "in real time x speed; Step: one camera frame; "
                                           "Reset: back to t = 0")
        self.buttons.on_click(self._on_button)
        self.fit_view = gui.add_button("Fit view", icon=viser.Icon.FOCUS_CENTERED,
                                       hint="frame camera, arm, hand and target in the 3D view")
        self.speed.on_update(self._on_speed)

    def _on_button(self, event: viser.GuiEvent) -> None:
        action = event.target.value
        if action == "Play":
            self.runner.play()
        elif action == "Pause":
            self.runner.pause()
        elif action == "Step":
            self.runner.step_once()
        elif action == "Reset":
            self.runner.reset()

    def _on_speed(self, event: viser.GuiEvent) -> None:
        if event.client is None:  # show_speed's assignment: the runner already runs at it
            return
        self.runner.set_speed(float(self.speed.value.lstrip("x")))

    def show_speed(self, speed: float) -> None:
        """Show a speed the runner already uses (a session played back): nothing is published."""
        label = speed_label(speed)
        if label in self.speed.options and label != self.speed.value:
            self.speed.value = label

    def show_preparation(self) -> None:
        """Refresh the preparing line and progress bar (every render tick: a paused run's view
        does not change, so the status line would not be redrawn)."""
        if self.preparation is None:
            return
        prep = self.preparation.state()
        text = prep.text()
        if text == self._prep_shown and (not text or prep.phase != "preparing"):
            return
        self.progress.value = round(100.0 * prep.fraction, 1)
        self.progress.visible = prep.phase == "preparing"
        self._prep_shown = text
        if self._view is not None:
            self.update(self._view)

    def update(self, view: RunView) -> None:
        """Refresh the status line (its state word is the metrics table's: RunView.state)."""
        self._view = view
        state = view.state
        prep = self._prep_shown  # what show_preparation last showed, so line and bar agree
        if view.error:
            text = f"**error**: {view.error}"
        elif state in (RunStatus.DIVERGED.word, RunStatus.LOST.word):
            text = f"**{state}** — {view.reason}. Press Reset."
        elif state in COMPLETED:
            text = f"{state} — press Play to run again"
        elif state == "paused" and view.t == 0.0 and view.frame == 0:
            text = "paused at t = 0 — press Play"
        else:
            text = state
        rate = ""
        if view.playing and view.actual_speed is not None:
            rate = f" (actual x{view.actual_speed:.2f}{', lagging' if view.lagging else ''})"
        self.status.content = (f"**t = {view.t:.1f} s** / {view.preset.scenario.duration_s:g} s · "
                               f"{text} · {speed_label(view.speed)}{rate}"
                               + (f"  \n{prep}" if prep else ""))  # a line of its own


class SetupPanel:
    """Scenario, disturbance, robot and camera controls, generated from the models."""

    def __init__(self, gui: viser.GuiApi, editor: PresetEditor):
        self.editor = editor
        self.controls: dict[str, Control] = {}
        add = self._add
        with gui.add_folder("Scenario"):
            add(gui, P.ScenarioParams, "kind", "scenario.kind")
            add(gui, P.ScenarioParams, "duration_s", "scenario.duration_s")
            self.kind_folders: dict[str, viser.GuiFolderHandle] = {}
            for kind in P.SCENARIO_KINDS:
                model = P.scenario_model(kind)
                with gui.add_folder(f"{kind} target") as folder:
                    for name, info in model.model_fields.items():
                        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
                        if extra.get("ui") is not None:  # waypoints etc. stay in the preset file
                            add(gui, model, name, f"scenario.{kind}.{name}")
                self.kind_folders[kind] = folder
        with gui.add_folder("Disturbance", expand_by_default=False):
            add(gui, P.NoiseParams, "sigma_px", "noise.sigma_px")
            add(gui, P.NoiseParams, "clip_px", "noise.clip_px")
            add(gui, P.NoiseParams, "seed", "noise.seed", reset=True)
            add(gui, P.CameraParams, "frame_period_s", "camera.frame_period_s")
            add(gui, P.CameraParams, "delay_frames", "camera.delay_frames")
        with gui.add_folder("Camera image", expand_by_default=False):
            gui.add_markdown("image: render every frame and detect the marker in it "
                             "(slower; see docs/images-and-rig.md)")
            add(gui, P.CameraParams, "measure", "camera.measure")
            add(gui, P.CameraParams, "max_lost_frames", "camera.max_lost_frames")
            for name in ("size_mm", "blur_px", "sensor_noise_dn", "level", "background",
                         "min_area_px"):
                add(gui, P.MarkerParams, name, f"marker.{name}")
        with gui.add_folder("Robot", expand_by_default=False):
            add(gui, P.RobotParams, "kinematics", "robot.kinematics")
            add(gui, P.RobotParams, "lag_tau_s", "robot.lag_tau_s")
            add(gui, P.RobotParams, "speed_limit_mm_s", "robot.speed_limit_mm_s")
            # Arm kinematics only (hidden in point kinematics, where they do nothing):
            add(gui, P.ArmParams, "joint_speed_limit_deg_s", "arm.joint_speed_limit_deg_s")
            add(gui, P.ArmParams, "damping", "arm.damping")
            add(gui, P.ControllerParams, "substeps", "controller.substeps")
            # The dynamic arm only (robot.kinematics = "mujoco", docs/mujoco.md):
            for key in MUJOCO_ONLY:
                name = key.split(".", 1)[1]
                self.controls[key] = add_control(gui, editor, P.MujocoParams, name, key,
                                                 label=MUJOCO_LABELS.get(name))
        with gui.add_folder("Camera pose", expand_by_default=True):
            gui.add_markdown("Drag the gizmo on the camera frustum in the 3D view to move the "
                             "camera while the hand tracks: no recalibration.")
            add(gui, P.CameraParams, "euler_deg", "camera.euler_deg")
            add(gui, P.CameraParams, "translation_mm", "camera.translation_mm")
            # euler_seq and pose_form are conventions of the preset file: shown, not edited here.
            self.convention = gui.add_markdown("")
        editor.add_listener(self.sync)
        self.sync(editor.preset)

    def _add(self, gui: viser.GuiApi, model: type, name: str, key: str, reset: bool = False) -> None:
        self.controls[key] = add_control(gui, self.editor, model, name, key, reset=reset)

    def sync(self, preset: Preset) -> None:
        for ctl in self.controls.values():
            ctl.sync(preset)
        cam = preset.camera
        self.convention.content = f"Angles: `{cam.euler_seq}` sequence; pose form `{cam.pose_form}`."
        for kind, folder in self.kind_folders.items():
            folder.visible = kind == preset.scenario.kind
        arm = preset.robot.kinematics in ("arm", "mujoco")
        for key in ARM_ONLY:
            for h in self.controls[key].handles:
                h.visible = arm
        for key in MUJOCO_ONLY:
            for h in self.controls[key].handles:
                h.visible = preset.robot.kinematics == "mujoco"
