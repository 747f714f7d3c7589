"""Bundled rig configurations (TOML): ``emulated``, ``crossprocess``, ``socketcan``."""
