"""The built-in presets, shipped inside the wheel as the package ``handeye_presets``."""
