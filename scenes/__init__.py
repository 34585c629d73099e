"""Example scenes shipped with clrender (see clrender/examples.py and docs/scene-format.md)."""
