"""Plan statuses come from one fixed table (issue 19, item 5): a Plan refuses any other,
the planners' code sets and compares statuses only through the table's constants, and
every status the planners produce is a key of it."""

import ast
import dataclasses
import math
import pickle
from pathlib import Path

import pytest

from pdfbench import plan_beta, plan_ocp
from pdfbench.models import make
from pdfbench.planning import STATUSES, Plan
from pdfbench.planning.status import CHECK_FAILED, CONVERGED, NO_ROOT, known_status
from pdfbench.validation import InputError

PLANNING = Path(__file__).resolve().parents[1] / "pdfbench" / "planning"

pytestmark = pytest.mark.fast


@pytest.fixture(scope="module")
def cartpole():
    return make("cartpole")


def test_a_plan_refuses_a_status_outside_the_table(cartpole):
    good = plan_beta(cartpole, 1.0, 5.0)
    assert good.status == CONVERGED and good.success
    for bad in ("Converged", "ok", "", None, 3):
        with pytest.raises(InputError, match="Plan status must be one of") as e:
            Plan(**{**{f.name: getattr(good, f.name) for f in dataclasses.fields(Plan)},
                    "status": bad})  # fmt: skip
        assert "\n" not in str(e.value)
    assert pickle.loads(pickle.dumps(good)).status == CONVERGED


def test_every_status_has_a_meaning():
    assert all(isinstance(v, str) and v for v in STATUSES.values())
    for s in STATUSES:
        assert known_status(s) == s


def test_planners_produce_statuses_of_the_table(cartpole):
    far = plan_beta(cartpole, 1e4, 1.0)
    assert not far.success and far.status == NO_ROOT
    loose = plan_beta(cartpole, 6 * math.pi, 10.0, nodes=8, check_tol=1e-14)
    assert loose.status in (CHECK_FAILED, CONVERGED)
    ocp = plan_ocp(cartpole, 1.0, 5.0)
    for p in (far, loose, ocp):
        assert p.status in STATUSES


def _status_literals(path: Path) -> list[tuple[str, str]]:
    """String literals set as a status (``status="..."``, ``"status": "..."``) or compared
    with one (``x.status == "..."``) in a module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.keyword) and node.arg == "status":
            value = node.value
            if isinstance(value, ast.Constant) and isinstance(value.value, str):
                found.append((f"{path.name}:{value.lineno} status={value.value!r}", value.value))
        if isinstance(node, ast.Dict):
            for k, v in zip(node.keys, node.values, strict=True):
                if isinstance(k, ast.Constant) and k.value == "status":
                    if isinstance(v, ast.Constant) and isinstance(v.value, str):
                        found.append((f"{path.name}:{v.lineno} 'status': {v.value!r}", v.value))
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            named = any(isinstance(s, ast.Attribute) and s.attr == "status" for s in sides)
            for s in sides if named else ():
                if isinstance(s, ast.Constant) and isinstance(s.value, str):
                    where = f"{path.name}:{s.lineno} compares status with {s.value!r}"
                    found.append((where, s.value))
    return found


def test_planning_code_names_statuses_only_through_the_table():
    """A status written out as text is a second copy of the table (an unknown one fails
    when the Plan is built): only the constants of pdfbench.planning.status are used."""
    literals = [
        hit
        for path in sorted(PLANNING.glob("*.py"))
        if path.name != "status.py"
        for hit, value in _status_literals(path)
        if value in STATUSES
    ]
    assert literals == []
