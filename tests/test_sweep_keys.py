"""Sweep CSVs keyed by their configuration (issue 23, task 2).

``sweep(..., folder=F)`` writes ``F/sweep_<system>_<hash>.csv``: a sweep of another
configuration into the same folder writes another file and never replaces it; the same
configuration again (rerun, resumed, shifts reordered) writes the same file.
"""

import json

import pandas as pd
import pytest

from pdfbench import models
from pdfbench.harness.store import STORE_NAME, Store
from pdfbench.harness.sweep import (
    COLUMNS,
    CONFIG_DIGITS,
    planner_options,
    sweep,
    sweep_config,
    sweep_file,
)
from pdfbench.validation import InputError

BETA = {"planners": ("beta",), "repeat": {"beta": 1}, "progress": False}


@pytest.fixture(scope="module")
def cartpole():
    return models.cartpole()


def _csvs(folder):
    return sorted(p.name for p in folder.glob("sweep_*.csv"))


def test_folder_sweep_writes_its_configuration_file(tmp_path, cartpole):
    df = sweep(cartpole, [1.0, 2.0], folder=tmp_path, **BETA)
    path = sweep_file(tmp_path, cartpole, [1.0, 2.0], planners=("beta",), repeat={"beta": 1})
    assert df.attrs["csv"] == str(path)
    head = "sweep_cartpole_"
    assert path.name.startswith(head) and len(path.stem) == len(head) + CONFIG_DIGITS
    assert _csvs(tmp_path) == [path.name]
    csv = pd.read_csv(path)
    assert list(csv.columns) == list(COLUMNS)
    assert csv["shift"].tolist() == [1.0, 2.0] and csv["J"].tolist() == df["J"].tolist()
    config = json.loads(path.with_suffix(".json").read_text())
    assert config == sweep_config(cartpole, [1.0, 2.0], planners=("beta",), repeat={"beta": 1})
    assert config["planners"] == ["beta"] and config["shifts"] == [1.0, 2.0]


def test_another_configuration_never_replaces_a_file(tmp_path, cartpole):
    first = sweep(cartpole, [1.0, 2.0], folder=tmp_path, **BETA)
    path = first.attrs["csv"]
    before = open(path).read()
    others = [
        sweep(cartpole, [1.0, 2.0, 3.0], folder=tmp_path, **BETA),  # grid
        sweep(cartpole, [1.0, 2.0], T=5.0, folder=tmp_path, **BETA),  # T
        sweep(models.cartpole(l=0.2), [1.0, 2.0], folder=tmp_path, **BETA),  # parameters
        sweep(cartpole, [1.0, 2.0], qb_bound=1.0, folder=tmp_path, **BETA),  # options
        sweep(  # planners
            cartpole,
            [1.0, 2.0],
            planners=("beta", "ocp"),
            repeat={"beta": 1, "ocp": 1},
            folder=tmp_path,
            progress=False,
        ),  # fmt: skip
    ]
    names = {df.attrs["csv"] for df in others}
    assert len(names) == len(others) and path not in names
    assert open(path).read() == before  # untouched
    assert len(_csvs(tmp_path)) == 1 + len(others)
    for df in others:  # each file holds its own sweep's rows only
        csv = pd.read_csv(df.attrs["csv"])
        pd.testing.assert_frame_equal(csv[["planner", "shift", "T"]], df[["planner", "shift", "T"]])
    with Store(tmp_path / STORE_NAME) as st:  # one store beside them holds every case
        # the first 2, shift 3, T 5 (2), l 0.2 (2), qb_bound (2), ocp (2; beta's are shared)
        assert len(st.frame()) == 2 + 1 + 2 + 2 + 2 + 2


def test_same_configuration_rewrites_its_own_file(tmp_path, cartpole):
    a = sweep(cartpole, [1.0, 2.0], folder=tmp_path, **BETA)
    b = sweep(cartpole, [2.0, 1.0, 2.0], folder=tmp_path, resume=True, **BETA)
    assert a.attrs["csv"] == b.attrs["csv"]
    assert _csvs(tmp_path) == [a.attrs["csv"].rsplit("/", 1)[-1]]
    csv = pd.read_csv(b.attrs["csv"])
    assert csv["shift"].tolist() == [1.0, 2.0]
    assert csv["solve_time_s"].tolist() == a["solve_time_s"].tolist()  # resumed, not redone


def test_configuration_hash_keys_what_changes_the_rows(cartpole):
    def name(**kw):
        return sweep_file("f", cartpole, kw.pop("shifts", [1.0, 2.0]), **kw).name

    base = name()
    assert name(shifts=[2.0, 1.0, 1.0]) == base  # a grid is a set of shifts
    assert name(shifts=[1.0 + 1e-14, 2.0]) == base  # rounded as cases are
    assert name(planners=("beta", "ocp"), repeat={"beta": 21, "ocp": 3}) == base  # defaults
    changed = [
        name(shifts=[1.0]),
        name(T=5.0),
        name(planners=("ocp", "beta")),  # qb_diff_rad compares the first two
        name(repeat={"beta": 1}),
        name(qb_bound=0.5),
        sweep_file("f", models.cartpole(l=0.2), [1.0, 2.0]).name,
    ]
    assert len(set(changed)) == len(changed) and base not in changed


def test_out_file_keeps_its_name(tmp_path, cartpole):
    df = sweep(cartpole, [1.0], out=tmp_path / "sweep_cartpole.csv", **BETA)
    assert df.attrs["csv"] == str(tmp_path / "sweep_cartpole.csv")
    assert _csvs(tmp_path) == ["sweep_cartpole.csv"]
    assert "csv" not in sweep(cartpole, [1.0], **BETA).attrs


def test_folder_arguments_are_checked(tmp_path, cartpole):
    with pytest.raises(InputError, match="not both"):
        sweep(cartpole, [1.0], out=tmp_path / "a.csv", folder=tmp_path, **BETA)
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="folder must be a folder"):
        sweep(cartpole, [1.0], folder=tmp_path / "file", **BETA)
    with pytest.raises(InputError, match="folder must be a folder"):
        sweep(cartpole, [1.0], folder="", **BETA)
    df = sweep(cartpole, [1.0], folder=tmp_path / "new" / "deep", **BETA)
    assert df.attrs["csv"].startswith(str(tmp_path / "new" / "deep"))


def test_default_solver_options_leave_case_keys_as_they_were():
    """solver_options=None is how the planners ran before it existed: not in the key."""
    for name in ("ocp", "transfer"):
        assert "solver_options" not in planner_options(name)
    assert {"tol", "max_iter", "N"} <= set(planner_options("ocp"))  # the others stay
