"""Drawing geometry and labels live with the model factories (issue 19, layout).

Every built-in system's geometry is found from the models layer, and the reports label
their figures from the systems' declared :class:`~pdfbench.models.Labels`, without
building a symbolic model.
"""

from pathlib import Path

import numpy as np
import pytest

from pdfbench import models
from pdfbench.harness.records import load
from pdfbench.models import core
from pdfbench.reports import animate, figures
from pdfbench.validation import InputError, InputTypeError

pytestmark = pytest.mark.fast

RESULTS = Path(__file__).resolve().parents[1] / "results"


@pytest.mark.parametrize("system", sorted(models.SYSTEMS))
def test_every_built_in_system_is_drawn_from_the_models_layer(system):
    model = models.make(system)
    fn = models.find_geometry(system)
    assert fn is models.GEOMETRY[system] is getattr(models, f"{system}_geometry")
    parts = models.geometry(model, np.array([0.3, 0.0, 0.2, 0.0]))
    assert parts and all(p.ndim == 2 and p.shape[1] == 2 for p in parts.values())
    assert all(np.all(np.isfinite(p)) for p in parts.values())


def test_the_old_home_still_registers_in_the_new_one():
    assert animate.register_geometry is models.register_geometry
    assert animate.geometry is models.geometry

    @animate.register_geometry("drawing_probe")
    def probe(model, x):
        return {"dot": np.array([x[0], 0.0])}

    try:
        assert models.find_geometry("drawing_probe") is probe
    finally:
        models.GEOMETRY.pop("drawing_probe")
    with pytest.raises(InputError, match="no drawing for the system 'drawing_probe'"):
        models.find_geometry("drawing_probe")
    with pytest.raises(InputTypeError, match="geometry must be callable"):
        models.find_geometry("cartpole", fn=3)


@pytest.mark.parametrize("system", sorted(models.SYSTEMS))
def test_declared_labels_are_the_models_own(system):
    model = models.make(system)
    assert models.labels(system) == model.labels
    assert models.labels(system).state_labels == model.state_labels


def _no_models(monkeypatch):
    """Building any model (a factory's bind, a new system) fails from here on."""

    def refuse(*args, **kwargs):
        raise AssertionError("a report built a symbolic model to label a figure")

    monkeypatch.setattr(core.System, "bind", refuse)
    monkeypatch.setattr(core, "build_system", refuse)
    monkeypatch.setattr(models, "make", refuse)
    monkeypatch.setattr(models.systems, "make", refuse)


def test_figures_are_labelled_without_building_a_model(monkeypatch, tmp_path):
    control = load(RESULTS, "control")
    drawn = []

    def keep_labels(fig, path, *axes):
        for ax in fig.axes:
            drawn.extend([ax.get_ylabel(), ax.get_xlabel(), *ax.get_legend_handles_labels()[1]])
        figures._plt().close(fig)
        return path

    monkeypatch.setattr(figures, "save", keep_labels)
    _no_models(monkeypatch)
    with pytest.raises(AssertionError, match="built a symbolic model"):
        models.cartpole(l=0.3)
    assert figures.control_figures(control, tmp_path)
    systems = set(control["control_figs_traj"]["system"])
    for system in systems:
        lab = models.LABELS[system]
        assert any(lab.state_labels[0] in t for t in drawn), system
        assert f"{lab.input_name} [{lab.input_unit}]" in drawn
