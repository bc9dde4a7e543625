"""A tall part's two halves sliced at once (two processes) give the same layers as one run."""

import os

import pytest
import trimesh

import hybridfab.additive.slicing.slicer as slicer
from hybridfab.additive.slicing import slice_mesh
from hybridfab.config.slicing import SliceSettings
from hybridfab.gcode.writer import write_plate
from hybridfab.machine import load_machine
from hybridfab.toolpath import Plate
from hybridfab.toolpath.features import Feature

MACHINE = load_machine("desktop")
pytestmark = pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="the split needs two CPUs")


def _tower(height=24.0):
    # a square tower with a round hole through it and a step at mid height: 120 layers, no support
    base = trimesh.creation.box((16, 16, height))
    base.apply_translation((100, 100, height / 2))
    hole = trimesh.creation.cylinder(radius=3.0, height=height + 2, sections=32)
    hole.apply_translation((100, 100, height / 2))
    step = trimesh.creation.box((6, 16, height / 2))
    step.apply_translation((111, 100, height / 4))
    return trimesh.boolean.union([base.difference(hole), step])


def _slice(mesh, settings, parallel, monkeypatch):
    monkeypatch.setattr(slicer, "PARALLEL_LAYERS", parallel)
    part = slice_mesh(mesh, settings, MACHINE, name="t")
    return part, slicer.LAST_SPLIT


def _text(mesh, settings, parallel, monkeypatch):
    part, how = _slice(mesh, settings, parallel, monkeypatch)
    return write_plate(Plate([part]), MACHINE), part.warnings, how


def test_the_halves_join_into_the_one_run_answer(monkeypatch):
    mesh, s = _tower(), SliceSettings()
    one, w1, how1 = _text(mesh, s, False, monkeypatch)
    two, w2, how2 = _text(mesh, s, True, monkeypatch)
    assert how1 == "one run" and how2.startswith("joined at layer"), how2
    assert two == one and w2 == w1


def test_halves_that_never_agree_fall_back_to_one_run(monkeypatch):
    # every state key made unique per process: the halves cannot be joined, the first goes on
    mesh, s = _tower(), SliceSettings()
    one, _, _ = _text(mesh, s, False, monkeypatch)
    key = slicer._state_key
    monkeypatch.setattr(slicer, "_state_key", lambda st: (os.getpid(), key(st)))
    two, _, how = _text(mesh, s, True, monkeypatch)
    assert how == "halves did not agree"
    assert two == one


def test_a_part_with_support_is_sliced_in_one_run(monkeypatch):
    # a T: the bar overhangs the stem, so the part has support (held from the bed up)
    stem = trimesh.creation.box((4, 4, 16))
    stem.apply_translation((100, 100, 8))
    bar = trimesh.creation.box((20, 4, 2))
    bar.apply_translation((100, 100, 17))
    mesh = trimesh.util.concatenate([stem, bar])
    part, how = _slice(mesh, SliceSettings(), True, monkeypatch)
    assert len(part.layers) >= slicer.SPLIT_MIN_LAYERS
    assert any(p.feature is Feature.SUPPORT for lay in part.layers for isl in lay.islands for p in isl.paths)
    assert how == "one run"
