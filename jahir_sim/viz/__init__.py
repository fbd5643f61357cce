"""Observers that turn an episode into something to look at (Rerun recordings).

`frames` (numpy only) is what the physics runner fills; `rerun_recorder` imports rerun-sdk lazily.
"""
