"""The claim/compute/commit loop shared by sweeps and studies: an interruption at any step
leaves whole rows and no claim behind, and Ctrl-C acts between steps."""

import os
import signal
from dataclasses import dataclass

import numpy as np
import pytest

from pdfbench.harness.engine import InterruptFlag, compute_cases, slots
from pdfbench.harness.executors import SerialExecutor, executor
from pdfbench.harness.progress import counter
from pdfbench.harness.store import MEASURED, Store, case_key


@dataclass(frozen=True)
class _Case:
    config: dict
    key: str


def _cases(n: int) -> list[_Case]:
    out = []
    for i in range(n):
        config = {"system": "toy", "planner": "p", "shift": float(i), "T": 1.0, "version": 1}
        out.append(_Case(config, case_key(config)))
    return out


def _row(c: _Case) -> dict:
    return {**dict.fromkeys(MEASURED), "success": True, "J": c.config["shift"]}


def _run(st, todo, *, submit=None, commit=None, stop=None, ex=None):
    return compute_cases(
        st,
        ex or SerialExecutor(),
        todo,
        submit=submit or (lambda ex, c: ex.submit(_row, c)),
        commit=commit or (lambda c, r: st.finish(c.key, c.config, r, None)),
        fresh_after=None,
        in_flight=1,
        bar=counter(len(todo), "test", enabled=False),
        stop=stop,
    )


def _stored(st) -> list[float]:
    return sorted(st.frame()["J"].tolist())


@pytest.mark.parametrize("step", ["submit", "commit"])
def test_an_interrupt_between_claim_and_commit_leaves_no_claim(tmp_path, step):
    todo = _cases(6)
    with Store(tmp_path / "s.sqlite") as st:

        def submit(ex, c):
            if step == "submit" and c.config["shift"] == 3:
                raise KeyboardInterrupt  # after the claim, before the future exists
            return ex.submit(_row, c)

        def commit(c, r):
            if step == "commit" and c.config["shift"] == 3:
                raise KeyboardInterrupt  # the future is popped, the row not yet stored
            st.finish(c.key, c.config, r, None)

        with pytest.raises(KeyboardInterrupt):
            _run(st, todo, submit=submit, commit=commit)
        assert _stored(st) == [0.0, 1.0, 2.0] and st.claims() == []
        assert _run(st, todo) == 3  # resume: exactly the missing cases
        assert _stored(st) == [float(i) for i in range(6)] and st.claims() == []


def test_ctrl_c_acts_between_steps_and_keeps_the_case_in_hand(tmp_path):
    # Whatever this process was started with (SIGINT ignored under nohup), the case needs
    # Python's own handler before the flag takes over; the flag must give it back.
    outer = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        _ctrl_c_case(tmp_path)
    finally:
        signal.signal(signal.SIGINT, outer)


def _ctrl_c_case(tmp_path):
    before = signal.getsignal(signal.SIGINT)
    todo = _cases(6)
    with Store(tmp_path / "s.sqlite") as st:

        def submit(ex, c):
            if c.config["shift"] == 2:
                os.kill(os.getpid(), signal.SIGINT)  # arrives while case 2 is computed
            return ex.submit(_row, c)

        with InterruptFlag() as stop, pytest.raises(KeyboardInterrupt):
            _run(st, todo, submit=submit, stop=stop)
        assert stop.raised
        assert _stored(st) == [0.0, 1.0, 2.0] and st.claims() == []
    assert signal.getsignal(signal.SIGINT) is before


def test_a_failing_case_releases_every_claim_and_raises(tmp_path):
    todo = _cases(4)
    with Store(tmp_path / "s.sqlite") as st:

        def boom(c):
            raise RuntimeError(f"case {c.config['shift']:g} failed")

        with pytest.raises(RuntimeError, match="case 0 failed"):
            _run(st, todo, submit=lambda ex, c: ex.submit(boom, c))
        assert st.claims() == [] and len(st.frame()) == 0


def test_cases_held_by_another_store_are_waited_for_not_computed(tmp_path):
    todo = _cases(3)
    path = tmp_path / "s.sqlite"
    with Store(path) as other, Store(path) as st:
        assert other.claim(todo[1].key) == "claimed"
        seen = []

        def submit(ex, c):
            seen.append(c.config["shift"])
            if len(seen) == 2:  # the other store finishes its case meanwhile
                other.finish(todo[1].key, todo[1].config, _row(todo[1]), None)
            return ex.submit(_row, c)

        assert _run(st, todo, submit=submit) == 2
        assert seen == [0.0, 2.0] and _stored(st) == [0.0, 1.0, 2.0] and st.claims() == []


def test_slots_scale_with_the_workers():
    assert slots(SerialExecutor(), 4) == 1
    with executor(2) as ex:
        assert slots(ex, 3) == 6


def test_release_all_leaves_other_stores_claims(tmp_path):
    todo = _cases(2)
    path = tmp_path / "s.sqlite"
    with Store(path) as a, Store(path) as b:
        assert a.claim(todo[0].key) == "claimed" and b.claim(todo[1].key) == "claimed"
        a.release_all()
        assert [c["key"] for c in a.claims()] == [todo[1].key]
        assert np.isfinite(b.claims()[0]["claimed_at"])


def test_the_flag_restores_the_previous_handler_and_keeps_an_ignored_sigint_ignored():
    from pdfbench.harness.engine import InterruptFlag

    def mine(signum, frame):
        pass

    old = signal.signal(signal.SIGINT, mine)
    try:
        with InterruptFlag():
            assert signal.getsignal(signal.SIGINT) is not mine
        assert signal.getsignal(signal.SIGINT) is mine
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with InterruptFlag():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)
