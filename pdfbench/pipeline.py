"""Compute, then record, then render: the one path from a study to results/.

``reproduce`` runs studies and saves their records; ``render`` writes every report and
figure whose records exist, from the records on disk only; ``stale`` lists what differs
between the committed reports and what the records render to.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .cache import clear
from .harness.files import write_atomic
from .harness.progress import progress
from .harness.provenance import CHECKOUT_ROOT, source_fingerprint
from .harness.records import audit, check_writable, load, load_manifest, save
from .reports import FIGURES, REPORTS, Report
from .reports.space import render as space_render
from .reports.space import space_figures
from .studies import STUDIES
from .validation import InputError, lookup

__all__ = ["reproduce", "render", "rendered", "stale", "outdated", "verify", "FIGURE_DIR"]

#: Figure folder inside a results folder.
FIGURE_DIR = "figures"


def reproduce(
    results: str | os.PathLike,
    only: Sequence[str] | None = None,
    *,
    show_progress: bool = True,
    figures: bool = True,
) -> list[Path]:
    """Run studies, save their records, render what depends on them.

    Parameters
    ----------
    results : path
        Results folder (created if needed).
    only : sequence of str, optional
        Study names (keys of :data:`pdfbench.studies.STUDIES`); default all.
    show_progress : bool, default True
        Progress display on stderr.
    figures : bool, default True
        Also draw the figures.

    Returns
    -------
    list of Path
        Every file written.

    Raises
    ------
    ValueError
        Unknown study name; or the folder, its ``records/`` or ``figures/`` (with
        ``figures``) or its manifest lock is read-only (checked before anything is
        computed: :func:`~pdfbench.harness.records.check_writable`).
    """
    names = list(STUDIES) if only is None else [s for s in dict.fromkeys(only)]
    studies = [lookup(STUDIES, n, "study") for n in names]
    root = check_writable(results, figures=figures)
    root.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for st in progress(studies, "reproduce", enabled=show_progress):
        frames = st.compute(st.config, show_progress)
        save(root, st.name, frames, st.config, extra_sources=st.sources)
        written += [root / "records" / f"{n}.csv" for n in frames]
        clear()  # each study builds what it needs: the process holds one study's solvers
    return written + render(root, touched=names, figures=figures)


def rendered(results: str | os.PathLike, touched: Iterable[str] | None = None) -> dict[Path, str]:
    """Every Markdown report whose records exist, rendered from them (nothing written).

    Parameters
    ----------
    results : path
        Results folder.
    touched : iterable of str, optional
        Only reports that need one of these record sets (default: all).

    Returns
    -------
    dict[Path, str]
        Destination -> Markdown.
    """
    return _rendered(Path(results), load_manifest(Path(results)), touched)


def _rendered(root: Path, manifest: dict, touched: Iterable[str] | None) -> dict[Path, str]:
    have = set(manifest)
    touched = None if touched is None else set(touched)
    out: dict[Path, str] = {}
    shipped = len(REPORTS)
    for i, rep in enumerate([*REPORTS.values(), *_user_studies(manifest).values()]):
        if not set(rep.needs) <= have:
            continue
        if touched is not None and not touched & set(rep.needs):
            continue
        sets = {n: load(root, n) for n in rep.needs}
        arg = next(iter(sets.values())) if len(sets) == 1 else sets
        try:
            pages = rep.render(arg)
        except KeyError as e:  # records of another version lack a field this report reads
            raise InputError(
                f"the records of {', '.join(rep.needs)} in {root} lack {e} that this version's "
                f"report needs: run `pdfbench reproduce --only {','.join(rep.needs)}`"
            ) from None
        for name, text in pages.items():
            if i >= shipped and root / name in out:  # a user's study never replaces a shipped page
                continue
            out[root / name] = text if text.endswith("\n") else text + "\n"
    return out


def render(
    results: str | os.PathLike, *, touched: Iterable[str] | None = None, figures: bool = True
) -> list[Path]:
    """Write every report (and figure) whose records exist, from the records on disk.

    Parameters
    ----------
    results : path
        Results folder.
    touched : iterable of str, optional
        Only what depends on these record sets (default: everything).
    figures : bool, default True
        Also draw the figures.

    Returns
    -------
    list of Path
        Files written.
    """
    root = Path(results)
    manifest = load_manifest(root)
    paths = [write_atomic(p, text) for p, text in _rendered(root, manifest, touched).items()]
    if figures:
        draw = {**FIGURES, **dict.fromkeys(_user_studies(manifest), space_figures)}
        for name, fn in draw.items():
            if name in manifest and (touched is None or name in set(touched)):
                paths += fn(load(root, name), root / FIGURE_DIR)
    return paths


def _user_studies(manifest: dict) -> dict[str, Report]:
    """The reports of ``pdfbench study`` record sets no shipped report reads (a user's own
    study file): each is rendered as ``pdfbench study`` renders it."""
    known = {n for rep in REPORTS.values() for n in rep.needs}
    out = {}
    for name, entry in manifest.items():
        cfg = entry.get("config") if isinstance(entry, dict) else None
        if name in known or not isinstance(cfg, dict):
            continue
        if cfg.get("kind") in ("planning", "control") and cfg.get("name") == name:
            out[name] = Report((name,), space_render)
    return out


def stale(results: str | os.PathLike) -> list[Path]:
    """Reports on disk that differ from what their records render to (or are missing).

    Parameters
    ----------
    results : path
        Results folder.

    Returns
    -------
    list of Path
        The stale or missing reports; empty when results/ is current.

    Raises
    ------
    InputError
        A record file that is missing, empty, or does not match its manifest entry (every
        study's records are checked, also those no report reads), or a study whose records
        carry no integrity record at all (saved by an older pdfbench: recompute it).
    """
    unverified = audit(results)
    if unverified:
        raise InputError(
            f"records of {', '.join(unverified)} in {results} carry no integrity record "
            f"(saved by an older pdfbench): run `pdfbench reproduce --only {unverified[0]}`"
        )
    out = []
    for path, text in rendered(results).items():
        if not path.exists() or path.read_text() != text:
            out.append(path)
    return out


def outdated(results: str | os.PathLike) -> list[str]:
    """Studies whose records were computed by code or configuration that has since changed.

    A study is outdated when the fingerprint of its computing sources and configuration
    files (:func:`~pdfbench.harness.provenance.source_fingerprint`: docstrings, comments
    and formatting do not count) differs from the one in its manifest entry, or when it
    has no records yet.

    Parameters
    ----------
    results : path
        Results folder.

    Returns
    -------
    list of str
        Names of :data:`~pdfbench.studies.STUDIES`, in their order.
    """
    manifest = load_manifest(results)
    out = []
    for name in STUDIES:
        entry = manifest.get(name)
        if entry is None:
            out.append(name)
            continue
        extra = [CHECKOUT_ROOT / e for e in entry.get("extra_sources", [])]
        if entry["provenance"].get("source_fingerprint") != source_fingerprint(extra):
            out.append(name)
    return out


#: Relative agreement a recomputed deterministic number must reach with its record.
VERIFY_RTOL = 1e-9


def verify(results: str | os.PathLike, sample: int = 3, seed: int = 0) -> dict:
    """Recompute a random sample of stored rows and compare their deterministic numbers.

    Every study with a ``recompute`` hook (``pdfbench.studies.Study``) gets ``sample``
    of its rows drawn (reproducibly, from ``seed``) and computed again from
    the row and the study's recorded configuration; each number must agree with the stored
    one to ``VERIFY_RTOL`` relative (absolutely for a stored zero).

    Parameters
    ----------
    results : path
        Results folder.
    sample : int, default 3
        Rows drawn per study.
    seed : int, default 0
        Seed of the draw.

    Returns
    -------
    dict
        ``checked`` (numbers compared), ``mismatches`` (one line each, naming the study,
        record, row and field), ``unchecked`` (studies without a hook).
    """
    rng = np.random.default_rng(seed)
    checked, bad, unchecked = 0, [], []
    for name in load_manifest(results):
        st = STUDIES.get(name)
        if st is None or st.recompute is None:
            unchecked.append(name)
            continue
        rs = load(results, name)
        rows = [(rec, i) for rec, df in rs.frames.items() for i in range(len(df))]
        for k in sorted(rng.choice(len(rows), size=min(sample, len(rows)), replace=False)):
            record, i = rows[int(k)]
            row = rs.frames[record].iloc[i]
            for field, value in st.recompute(record, row, rs.config).items():
                checked += 1
                if not _agrees(float(row[field]), float(value)):
                    bad.append(
                        f"{name}/{record} row {i}: {field} is {float(row[field])!r} in the "
                        f"record, {float(value)!r} recomputed"
                    )
    return {"checked": checked, "mismatches": bad, "unchecked": unchecked}


def _agrees(stored: float, again: float) -> bool:
    if math.isnan(stored) or math.isnan(again):
        return math.isnan(stored) and math.isnan(again)
    return abs(stored - again) <= VERIFY_RTOL * max(abs(stored), abs(again)) or stored == again
