"""The cell's MJCF assets (arm, gripper, hand), installed as the package `jahir_sim.assets`.

This folder stays at the top of the repository (Menagerie style: one folder a model, each with its
own README); `pyproject.toml` maps it onto `jahir_sim.assets`, so a wheel carries it and
`importlib.resources.files("jahir_sim.assets")` finds it in a checkout, an editable install and a
wheel alike. Code reads it through `jahir_sim.cell.builder.ASSETS`.
"""
