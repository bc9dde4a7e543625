"""Stateless geometry over numpy arrays; all tolerances in :mod:`hybridfab.geometry.tolerances`."""
