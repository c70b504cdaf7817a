"""The CLI contract on arbitrary argv for the subcommands test_contract.py does not drive.

sweep, study, reproduce, report, tables, figures, animate and cache, in-process: exit 0, 1
or 2 only; never a traceback or an internal error; on exit 2 exactly one stderr line
``pdfbench: error: ...`` and nothing on stdout; with ``--json`` and exit 0 or 1, stdout is
exactly one JSON object. Every generated case is cheap: tiny grids, one worker, and the
expensive subcommands (reproduce, tables, figures) always get at least one bad argument.
"""

from __future__ import annotations

import json
import textwrap

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pdfbench.cli import main

FUZZ = settings(
    max_examples=25,
    derandomize=True,
    database=None,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

WILD = st.one_of(
    st.sampled_from(
        ["", " ", "-", "--", "nan", "-inf", "inf", "1e999", "-1", "0", "99999999999"]
        + ["9" * 25, "1e-400", "\u0663", "0x10", "1_0", "é", "\x00", "--json", "-h"]
    ),
    st.floats().map(repr),
    st.integers(-(10**30), 10**30).map(str),
    st.text(max_size=6),
)


def mostly(good, bad=WILD, odds=5):
    return st.sampled_from(range(odds)).flatmap(lambda i: bad if i == 0 else good)


@pytest.fixture(scope="module")
def place(tmp_path_factory):
    """Folders and files the generated argv point at."""
    root = tmp_path_factory.mktemp("fuzz")
    (root / "afile").write_text("x")
    (root / "garbage.toml").write_text("[study\nname = ")
    (root / "empty.toml").write_text("")
    (root / "sched.json").write_text("not json")
    for name, study, grid in (
        ("tiny", "", 'shift = [1.0]\nplanners = ["beta"]'),
        ("two", "", 'shift = [1.0, 2.0]\nplanners = ["beta"]'),
        ("badT", "", 'shift = [1.0]\nplanners = ["beta"]\nT = -1'),
        ("badname", "", 'shift = [1.0]\nplanners = ["beta"]'),
        ("unknownaxis", "", "wobble = [1.0]"),
    ):
        nm = "../../x" if name == "badname" else name
        (root / f"{name}.toml").write_text(
            textwrap.dedent(
                f"""
                [study]
                kind = "planning"
                system = "cartpole"
                name = "{nm}"
                {study}
                [grid]
                {grid}
                """
            )
        )
    return root


def out_paths(root):
    return st.sampled_from(
        [
            str(root / "out"),
            str(root / "out2" / "deep"),
            str(root / "afile"),
            str(root / "afile" / "sub"),
            "",
            "/proc/none/x",
        ]
    )


def _pairs(draw, options):
    argv = []
    for opt, val in draw(st.permutations(options)):
        if val is None:
            argv.append(opt)
        elif draw(st.booleans()) and draw(st.booleans()):
            argv.append(f"{opt}={val}")
        else:
            argv += [opt, val]
    return argv


def _optional(draw, table):
    return [(o, draw(s)) for o, s in table if draw(st.booleans())]


def _flags(draw, *flags):
    return [(f, None) for f in flags if draw(st.booleans())]


def check(capsys, argv, *, quiet=True):
    rc = main(argv)
    cap = capsys.readouterr()
    out, err = cap.out, cap.err
    assert rc in (0, 1, 2), (argv, rc, err)
    if rc == 0 and any(a in ("-h", "--help") or a.startswith("-h") for a in argv):
        return rc
    assert "Traceback" not in err and "internal error" not in err, (argv, err)
    if rc == 2:
        assert out == "", (argv, out)
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("pdfbench: error: "), (argv, err)
        return rc
    if "--json" in argv:
        obj = json.loads(out)
        assert isinstance(obj, dict), (argv, out[:200])
    return rc


SHIFTS = mostly(st.sampled_from(["0:1:2", "0:1:1", "-1:1:3", "1:2pi:2", "0:0:1"]))
INT_SMALL = mostly(st.sampled_from(["1", "2", "3"]))
BAD_TIMEOUT = st.sampled_from(["nan", "-1", "0", "", "abc", "1e999", "inf", "-inf"])
BAD_WORKERS = st.sampled_from(["0", "-1", "99999999999", "1.5", "", "x", "1e3", "1025"])


@st.composite
def sweep_argv(draw, root):
    opts = [("--system", draw(mostly(st.sampled_from(["cartpole", "ballbot"]))))]
    opts.append(("--shifts", draw(SHIFTS)))
    opts += _optional(
        draw,
        [
            ("--T", mostly(st.sampled_from(["1", "5", "10"]))),
            ("--param", mostly(st.sampled_from(["l=0.2", "mp=2"]))),
            ("--qb-bound", mostly(st.sampled_from(["0.3", "1"]))),
            ("--planners", mostly(st.sampled_from(["beta", "beta,beta", "magic", ","]))),
            ("--out", out_paths(root)),
            ("--workers", mostly(st.just("1"), BAD_WORKERS)),
            ("--timeout", BAD_TIMEOUT),
            ("--repeat", INT_SMALL),
        ],
    )
    if not any(o == "--planners" for o, _ in opts):
        opts.append(("--planners", "beta"))  # the default includes ocp: slower
    opts += _flags(draw, "--resume", "--force", "--retry-failed", "--json")
    return ["sweep", *_pairs(draw, [*opts, ("--no-progress", None)])]


@FUZZ
@given(data=st.data())
def test_sweep_contract(capsys, place, data):
    check(capsys, data.draw(sweep_argv(place)))


@st.composite
def study_argv(draw, root):
    target = draw(
        mostly(
            st.sampled_from(
                ["tiny", "two", "badT", "badname", "unknownaxis", "garbage", "empty"]
            ).map(lambda n: str(root / f"{n}.toml")),
            st.sampled_from(["", "nope", str(root / "missing.toml"), str(root / "afile")]),
        )
    )
    opts = _optional(
        draw,
        [
            ("--out", out_paths(root)),
            ("--workers", mostly(st.just("1"), BAD_WORKERS)),
            ("--timeout", BAD_TIMEOUT),
            ("--scheduler", st.sampled_from([str(root / "missing.json"), ""])),
        ],
    )
    opts += _flags(draw, "--resume", "--force", "--retry-failed", "--json", "--list")
    argv = ["study", *_pairs(draw, [*opts, ("--no-progress", None), ("--no-figures", None)])]
    if draw(st.booleans()):
        argv.append(target)
    return argv


@FUZZ
@given(data=st.data())
def test_study_contract(capsys, place, data):
    argv = data.draw(study_argv(place))
    check(capsys, argv)


BAD_ONLY = st.sampled_from(["", ",,", "nope", "tables,,", "tables,nope", " "])


@st.composite
def reproduce_argv(draw, root):
    # always at least one bad argument: a valid reproduce runs every study (minutes)
    bad_only = draw(st.booleans())
    only = draw(BAD_ONLY) if bad_only else draw(st.sampled_from(["tables", "ocp", "remedies"]))
    out = draw(
        out_paths(root)
        if bad_only
        else st.sampled_from([str(root / "afile"), str(root / "afile" / "x"), ""])
    )
    opts = [("--only", only), ("--out", out), ("--no-progress", None)]
    opts += _flags(draw, "--stale", "--json")
    return ["reproduce", *_pairs(draw, opts)]


@FUZZ
@given(data=st.data())
def test_reproduce_contract(capsys, place, data):
    argv = data.draw(reproduce_argv(place))
    assert check(capsys, argv) == 2


@pytest.fixture(scope="module")
def records(place):
    """A results folder holding one tiny study's records."""
    out = place / "results"
    assert main(["study", str(place / "tiny.toml"), "--out", str(out), "--no-progress"]) == 0
    return out


@st.composite
def report_argv(draw, root, records):
    folder = draw(
        st.sampled_from(
            [str(records)] * 3 + [str(root / "empty"), str(root / "afile"), "", "/proc/none"]
        )
    )
    opts = [("--out", folder)]
    opts += _optional(
        draw,
        [
            ("--sample", mostly(st.sampled_from(["1", "2"]))),
            ("--seed", mostly(st.sampled_from(["0", "7"]))),
        ],
    )
    opts += _flags(draw, "--check", "--verify", "--no-figures", "--json")
    return ["report", *_pairs(draw, opts)]


@FUZZ
@given(data=st.data())
def test_report_contract(capsys, place, records, data):
    check(capsys, data.draw(report_argv(place, records)))


@st.composite
def tables_argv(draw, root):
    # always a bad --planners, --system or --out: a valid run computes whole tables
    bad = draw(st.sampled_from(["planners", "system", "out"]))
    planners = {
        "planners": draw(st.sampled_from(["beta", "ocp,beta,ocp", "", "poly2,ocp", "beta,x"])),
    }.get(bad, "beta,ocp")
    system = (
        draw(st.sampled_from(["segway2", "", "CARTPOLE", "x.py:f"]))
        if bad == "system"
        else ("cartpole")
    )
    out = draw(st.sampled_from([str(root / "afile"), ""])) if bad == "out" else str(root / "t")
    opts = [("--planners", planners), ("--system", system), ("--out", out)]
    opts += _flags(draw, "--verbose", "--json") + [("--no-progress", None)]
    return ["tables", *_pairs(draw, opts)]


@FUZZ
@given(data=st.data())
def test_tables_contract(capsys, place, data):
    assert check(capsys, data.draw(tables_argv(place))) == 2


@st.composite
def figures_argv(draw, root):
    out = draw(st.sampled_from([str(root / "afile"), str(root / "afile" / "x"), ""]))
    return ["figures", *_pairs(draw, [("--out", out), *_flags(draw, "--json", "--no-progress")])]


@settings(FUZZ, max_examples=8)
@given(data=st.data())
def test_figures_contract(capsys, place, data):
    assert check(capsys, data.draw(figures_argv(place))) == 2


@st.composite
def animate_argv(draw, root):
    # valid runs are a few frames at the lowest resolution; the rest are refusals
    valid = draw(st.sampled_from(range(6))) == 0
    opts = [("--system", "cartpole"), ("--shift", "1")]
    if valid:
        ext = draw(st.sampled_from(["gif", "png"]))
        opts += [("--out", str(root / f"a.{ext}")), ("--dpi", "20")]
        opts += [("--still", "0.5")] if ext == "png" else [("--frames", "2")]
    else:
        opts += [("--frames", "2"), ("--dpi", "20")]
        bad = draw(
            st.sampled_from(
                [
                    ("--frames", WILD),
                    ("--dpi", WILD),
                    ("--fps", WILD),
                    ("--still", WILD),
                    ("--T", WILD),
                    ("--shift", WILD),
                    ("--qb-bound", WILD),
                    ("--param", st.sampled_from(["l=0", "x=1", "l", "mp=1e308"])),
                    ("--planner", st.sampled_from(["magic", "", "beta,beta,beta"])),
                    (
                        "--out",
                        st.sampled_from([str(root / "a.txt"), str(root / "af" / "a.gif")]),
                    ),
                    ("--system", st.sampled_from(["segway2", "", "nofile.py:f"])),
                ]
            )
        )
        val = draw(bad[1])
        opts = [(o, v) for o, v in opts if o != bad[0]] + [(bad[0], val)]
        if bad[0] != "--out":
            opts.append(("--out", str(root / "b.gif")))
    opts += _flags(draw, "--json")
    return ["animate", *_pairs(draw, opts)]


@settings(FUZZ, max_examples=20)
@given(data=st.data())
def test_animate_contract(capsys, place, data):
    check(capsys, data.draw(animate_argv(place)))


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("PDFBENCH_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@FUZZ
@given(
    action=mostly(st.sampled_from(["info", "clear"])),
    flags=st.lists(st.sampled_from(["--json", "--bogus", "extra", "-h"]), max_size=2),
    limit=st.one_of(st.none(), WILD),
)
def test_cache_contract(capsys, own_cache, monkeypatch, action, flags, limit):
    if limit is None:
        monkeypatch.delenv("PDFBENCH_CACHE_MAX_MB", raising=False)
    else:
        monkeypatch.setenv("PDFBENCH_CACHE_MAX_MB", limit.replace("\x00", ""))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a bad limit warns, once, by design
        check(capsys, ["cache", action, *flags])


@FUZZ
@given(
    argv=st.lists(
        st.one_of(
            WILD,
            st.sampled_from(
                ["sweep", "study", "report", "cache", "tables", "reproduce", "figures"]
                + ["animate", "--version", "--help", "--json", "--out", "--only", "--bogus"]
            ),
        ),
        max_size=4,
    )
)
def test_random_tokens_contract(capsys, argv):
    """Random tokens: never anything but a usage error, help or the version."""
    if argv and argv[0] in ("reproduce", "figures", "tables", "study", "sweep", "report", "cache"):
        argv = [argv[0], "--no-such-option", *argv[1:]]  # never a full run
    rc = check(capsys, argv)
    assert rc in (0, 2)
