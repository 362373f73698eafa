"""handeye_core: the simulation library. ``handeye_core.Controller`` is the step API
(controller.py), imported on first use so that ``import handeye_core`` stays light."""


def __getattr__(name: str):
    if name == "Controller":
        from .controller import Controller

        return Controller
    raise AttributeError(f"module 'handeye_core' has no attribute {name!r}")
