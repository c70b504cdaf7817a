"""Study files that cannot mean what they say are refused before anything runs (found by an
adversarial review): each with one line naming the problem, exit status 2 on the CLI."""

import pytest

from pdfbench.cli import main
from pdfbench.studies import space
from pdfbench.validation import InputError

pytestmark = pytest.mark.fast

PLAN = {"kind": "planning", "system": "cartpole"}


def _cfg(study, grid=None, sample=None):
    data = {"study": study, "grid": grid or {}}
    if sample is not None:
        data["sample"] = sample
    return space.config_of(data, "t")


@pytest.mark.parametrize(
    "study, grid, sample, match",
    [
        # a shift range whose values leave the planners' range (a written 1e300 did raise)
        (PLAN, {"planners": ["beta"], "shift": "0:1e300:2"}, None, r"shift = 1e\+300 is outside"),
        # the optimum takes no bound: its J would be the unbounded one beside bounded plans
        ({**PLAN, "qb_bound": 0.3}, {"planners": ["beta", "optimum"], "shift": 1.0}, None,
         "'optimum' is the unbounded"),
        ({**PLAN, "qb_bound": 0.3}, {"shift": 1.0},
         {"n": 2, "seed": 1, "planners": ["ocp", "optimum"]}, "'optimum' is the unbounded"),
        # the gains of the FAT law are positive, as `pdfbench control --K` requires
        ({"kind": "control", "system": "cartpole", "K": [0.0, 5.0, 5.0, 5.0]},
         {"mass_factor": [1.0]}, None, "K must hold positive numbers"),
        ({"kind": "control", "system": "cartpole", "K": [-1.0, 5.0, 5.0, 5.0]},
         {"mass_factor": [1.0]}, None, "K must hold positive numbers"),
        # a control study without a plan to track has no T: it was silently dropped
        ({"kind": "control", "system": "cartpole"}, {"T": [5.0, 10.0]}, None,
         "give a shift axis too"),
        ({"kind": "control", "system": "cartpole"}, {"mass_factor": [1.0]},
         {"n": 2, "seed": 1, "T": {"uniform": [5.0, 10.0]}}, "give a shift axis too"),
        # a file's factory cannot reach the workers: the message says what to do instead
        ({**PLAN, "system": "mine.py:make_it"}, {"planners": ["beta"], "shift": 1.0}, None,
         "install FILE.py's factory as a plugin"),
        (PLAN, {"planners": ["nope"], "shift": 1.0}, None, r"known: .*optimum"),
        # a written parameter value out of range is the file's error, named as such
        (PLAN, {"planners": ["beta"], "shift": 1.0, "params": {"l": [0.1, 0.0]}}, None,
         r"\[grid\] params.l = 0: parameter 'l' of cartpole must be positive"),
    ],
)  # fmt: skip
def test_refused_with_one_line(study, grid, sample, match):
    with pytest.raises(InputError, match=match) as e:
        _cfg(study, grid, sample)
    assert "\n" not in str(e.value)


def test_a_normal_spread_of_zero_draws_the_mean():
    cfg = _cfg(PLAN, {"planners": ["beta"], "shift": 1.0},
               {"n": 3, "seed": 1, "T": {"normal": [10.0, 0.0]}})  # fmt: skip
    assert cfg["sample"]["T"] == {"normal": [10.0, 0.0]}
    assert {c.config["T"] for c in space.expand(cfg)} == {10.0}
    for bad in ([10.0, -1.0], [10.0, float("inf")], [0.0, 1.0]):
        with pytest.raises(InputError, match="normal needs|finite number|T = 0"):
            _cfg(PLAN, {"planners": ["beta"], "shift": 1.0},
                 {"n": 3, "seed": 1, "T": {"normal": bad}})  # fmt: skip


def test_a_bound_with_a_bounded_planner_only_still_runs():
    cfg = _cfg({**PLAN, "qb_bound": 0.3}, {"planners": ["beta", "ocp"], "shift": 1.0})
    assert cfg["qb_bound"] == 0.3


def test_the_cli_exits_2(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(
        '[study]\nkind = "planning"\nsystem = "cartpole"\nqb_bound = 0.3\n'
        '[grid]\nshift = "20pi"\nplanners = ["beta", "ocp", "optimum"]\n'
    )
    assert main(["study", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "'optimum' is the unbounded" in err and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_the_optimum_records_its_solves_time_not_the_solvers_build(monkeypatch):
    # found by a new user: a worker's first optimum recorded ~25 s of building as solve time
    import dataclasses

    from pdfbench import models, plan_beta
    from pdfbench.numerics import richardson
    from pdfbench.planning import ocp

    base = plan_beta(models.cartpole(), 1.0)
    fake = {200: (0.25, 1.0), 400: (0.5, 1.001)}

    def plan_ocp(model, shift, T, *, method, N, refine):
        seconds, J = fake[N]
        return dataclasses.replace(base, J=J, solve_time_s=seconds)

    monkeypatch.setattr(ocp, "plan_ocp", plan_ocp)
    got = ocp.converged_optimum(models.cartpole(), 1.0)
    assert got.solve_time_s == 0.75 and got.success
    assert got.J == richardson(1.0, 1.001, 2.0, ocp.ORDER)
    assert ocp.converged_cost(models.cartpole(), 1.0) == (got.J, True)
