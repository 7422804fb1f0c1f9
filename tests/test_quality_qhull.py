"""ε's two Qhull paths on the installed SciPy: the private ``scipy.spatial._qhull._Qhull`` run and the
public ``ConvexHull`` fallback give the same facet offsets, and the fallback is taken without the private one.

kamlog/sim/quality.py calls SciPy's private Qhull wrapper to skip ConvexHull's volume and area (about 10 %
of a 6-D hull). A SciPy release may move it; then the import fails and the public path must take over with
the same ε, so that recorded runs do not move by a bit.
"""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from kamlog.sim import quality


def _grasps(seed: int = 3, count: int = 12):
    """Contact sets of 2-9 contacts on a sphere of radius 0.05 around the centre of mass, pushing inwards."""
    rng = np.random.default_rng(seed)
    for k in range(count):
        n_contacts = 2 + k % 8
        directions = rng.normal(size=(n_contacts, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        yield 0.05 * directions, -directions


def _wrench_sets():
    for positions, normals in _grasps():
        wrenches = quality.contact_wrenches(positions, normals, np.zeros(3), 0.05)
        yield wrenches
        yield wrenches[:, :3]  # the 3-D force hull of the early rejection's kind


class _CountingConvexHull:
    """The real ConvexHull, counted: shows which path quality.py took."""

    def __init__(self):
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return ConvexHull(*args, **kwargs)


def _offsets_and_epsilons():
    offsets = [quality.hull_offsets(w) for w in _wrench_sets()]
    epsilons = [quality.epsilon_l1(p, n, np.zeros(3), 0.05) for p, n in _grasps()]
    return offsets, epsilons


def test_private_qhull_is_the_path_taken_on_this_scipy(monkeypatch):
    if quality._Qhull is None:
        pytest.skip("this SciPy has no scipy.spatial._qhull._Qhull: kamlog runs on the ConvexHull fallback")
    spy = _CountingConvexHull()
    monkeypatch.setattr(quality, "ConvexHull", spy)
    offsets, _ = _offsets_and_epsilons()
    assert spy.calls == 0
    assert len(offsets) == 24


def test_private_and_public_paths_give_identical_offsets_and_epsilon(monkeypatch):
    if quality._Qhull is None:
        pytest.skip("this SciPy has no scipy.spatial._qhull._Qhull: there is only one path to compare")
    private_offsets, private_epsilons = _offsets_and_epsilons()
    spy = _CountingConvexHull()
    monkeypatch.setattr(quality, "_Qhull", None)
    monkeypatch.setattr(quality, "ConvexHull", spy)
    public_offsets, public_epsilons = _offsets_and_epsilons()
    assert spy.calls > 0  # the fallback ran
    for private, public in zip(private_offsets, public_offsets, strict=True):
        assert np.array_equal(private, public)  # bit for bit, not approximately
    assert private_epsilons == public_epsilons
    assert sum(e > 0 for e in private_epsilons) >= 3  # some sets are in force closure: ε is not trivially 0


def test_fallback_is_taken_when_scipy_has_no_private_qhull(monkeypatch):
    """Import quality.py as if SciPy had moved its private wrapper: the import succeeds, ε is unchanged."""
    reference_offsets, reference_epsilons = _offsets_and_epsilons()
    try:
        with monkeypatch.context() as m:
            m.setitem(sys.modules, "scipy.spatial._qhull", None)  # `from scipy.spatial._qhull import ...` fails
            importlib.reload(quality)
            assert quality._Qhull is None
            spy = _CountingConvexHull()
            m.setattr(quality, "ConvexHull", spy)
            offsets, epsilons = _offsets_and_epsilons()
            assert spy.calls >= len(offsets)  # every hull went through ConvexHull
    finally:
        importlib.reload(quality)  # the module as the installed SciPy gives it, for the other tests
    for reference, fallback in zip(reference_offsets, offsets, strict=True):
        assert np.array_equal(reference, fallback)
    assert epsilons == reference_epsilons
