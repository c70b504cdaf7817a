"""Shared test helpers: run the CLI of the code under test."""

import subprocess
import sys

import casadi as ca

from pdfbench import models

#: The command line of the package under test (never whatever `pdfbench` is on PATH).
EXE = [sys.executable, "-m", "pdfbench"]


def run(*args, timeout=600):
    """Run ``pdfbench ARGS`` as a subprocess; return the CompletedProcess."""
    return subprocess.run([*EXE, *args], capture_output=True, text=True, timeout=timeout)


def run_all(*argvs, timeout=600):
    """Run independent ``pdfbench ARGS`` commands as subprocesses at once (the suite runs
    serially on two cores); return their CompletedProcesses, in order."""
    pipe = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True}
    procs = [subprocess.Popen([*EXE, *args], **pipe) for args in argvs]
    try:
        outs = [p.communicate(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate()
    return [
        subprocess.CompletedProcess(p.args, p.returncode, out, err)
        for p, (out, err) in zip(procs, outs, strict=True)
    ]


def cartpole_twin(m=1.0, mp=1.0, l=0.1, g=9.8):
    """The cart-pole of eqs. (43)-(44) built from its kinetic and potential energy."""
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = (
        0.5 * (m + mp) * dq[0] ** 2
        - mp * l * ca.cos(q[1]) * dq[0] * dq[1]
        + 0.5 * (4 / 3 * mp * l**2) * dq[1] ** 2
    )
    V = -mp * g * l * ca.cos(q[1])
    return models.from_lagrangian(
        "cp",
        T,
        V,
        q,
        dq,
        (1.0, 0.0),
        coords=("s", "theta"),
        coord_units=("m", "rad"),
        input_name="f",
        input_unit="N",
    )


def ballbot_twin(m=2.0, mp=1.0, R=0.2, l=0.3, g=9.8, kc=4 / 3):
    """The ballbot of eqs. (45)-(46) from its energies: hoop angle phi and body angle theta
    absolute, joint torque (-tau, tau), so eq. (45) is the sum of the two Lagrange equations."""
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    Jc, Jp = (kc * m + mp) * R**2, 4 / 3 * mp * l**2
    c = ca.cos(q[1])
    T = 0.5 * Jc * dq[0] ** 2 - mp * R * l * c * dq[0] * dq[1] + 0.5 * Jp * dq[1] ** 2
    V = -mp * g * l * c
    return models.from_lagrangian("bb", T, V, q, dq, (-1.0, 1.0), coords=("phi", "theta"))


def converged_cost_of(system: str, shift: float, T: float):
    """``converged_cost(models.make(system), shift, T)``: run in conftest's background process
    (a module-level function, so that a spawned process can import it)."""
    from pdfbench import cache
    from pdfbench.planning.ocp import converged_cost

    if _LAST_SYSTEM and _LAST_SYSTEM[-1] != system:
        cache.clear()  # the previous system's NLPs are not needed again: free their memory
    _LAST_SYSTEM[:] = [system]
    return converged_cost(models.make(system), shift, T)


_LAST_SYSTEM: list = []
