"""Read ACR votes (thesis §5.3: Absolute Category Rating, ITU-T P.910) from CSV.

The file has a header ``subject,image,vote`` and one row per vote, in any
column order; optional columns:

* ``excluded`` (0/1, empty = 0): 1 drops that vote from the analysis; it is
  counted in :attr:`Votes.n_excluded`, never used.  ``holo2d acr export``
  sets it on every vote of a subject who failed the visual screening
  (Snellen / Ishihara, thesis §5.3.2); such a subject has no usable vote.
* ``method``: the extraction method of the image, for the grouping of
  thesis Table 6.4 (one method per image).

Other columns are ignored.  An empty ``vote`` is a missing vote: it stays
missing (``NaN``), nothing is invented for it.  Votes are whole numbers on
the 1-5 or the 0-4 scale (auto-detected over the whole file, or given).
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from holo2d.errors import InputError
from holo2d.study.stats import (ACR_LABELS, VOTE_SCALES, acr_category, bt500_screening,
                                category_shares, detect_vote_scale, mos_ci, to_acr_scale)

REQUIRED_COLUMNS = ("subject", "image", "vote")


@dataclass(frozen=True)
class Votes:
    """ACR votes as a subjects x images table.

    Attributes
    ----------
    subjects, images : tuple of str
        In order of first appearance in the file.
    matrix : (n_subjects, n_images) ndarray of float
        Votes on the file's scale; ``NaN`` = no (usable) vote.
    scale : {"1-5", "0-4"}
        The vote scale (detected or given).
    methods : dict
        ``image -> method`` where the file has a ``method`` column.
    n_excluded : int
        Votes dropped by ``excluded = 1``.
    source : str
        The file the votes came from.
    """

    subjects: tuple
    images: tuple
    matrix: np.ndarray
    scale: str
    methods: dict = field(default_factory=dict)
    n_excluded: int = 0
    source: str = ""

    def acr04(self):
        """The votes on the 0-4 ACR scale (``NaN`` kept)."""
        return to_acr_scale(self.matrix, self.scale)


def read_votes(path, scale="auto"):
    """Read an ACR votes CSV file.

    Parameters
    ----------
    path : str or Path
        CSV with the header ``subject,image,vote`` (optional ``excluded``,
        ``method``).
    scale : {"auto", "1-5", "0-4"}
        Vote scale; ``"auto"``: 0-4 if a 0 occurs, 1-5 otherwise (see
        :func:`holo2d.study.stats.detect_vote_scale`).

    Returns
    -------
    Votes

    Raises
    ------
    InputError
        One line naming the file, the line and the fix, if the file is
        missing, not UTF-8 text, lacks a column, holds a vote that is not a
        whole number of the scale, an ``excluded`` other than 0/1, the same
        subject and image twice, two methods for one image, or no vote.
    """
    from holo2d.io import read_text
    path = Path(path)
    text = read_text(path, "votes file", "a CSV file with the header subject,image,vote",
                     save_as="a UTF-8 CSV")
    return parse_votes(text, scale=scale, source=str(path))


def parse_votes(text, scale="auto", source="<votes>"):
    """Parse the text of an ACR votes CSV (see :func:`read_votes`)."""
    if scale not in ("auto",) + VOTE_SCALES:
        raise InputError(f"unknown vote scale {scale!r}; use auto, 1-5 or 0-4")
    rows = csv.reader(io.StringIO(text))
    header = None
    for header in rows:
        if any(cell.strip() for cell in header):
            break
    else:
        raise InputError(f"{source} is empty; write the header subject,image,vote and one row "
                         "per vote")
    names = [h.strip().lower() for h in header]
    missing = [c for c in REQUIRED_COLUMNS if c not in names]
    if missing:
        raise InputError(f"{source}: header lacks {', '.join(missing)} (found "
                         f"{','.join(names) or 'nothing'}); the header must be "
                         "subject,image,vote[,excluded][,method]")
    dup = {n for n in names if n and names.count(n) > 1}
    if dup:
        raise InputError(f"{source}: column {sorted(dup)[0]!r} appears twice in the header; "
                         "keep one")
    col = {n: names.index(n) for n in names}
    subjects, images, cells, methods = {}, {}, {}, {}
    n_excluded = 0
    for row in rows:
        line = rows.line_num
        if not any(c.strip() for c in row):
            continue
        if len(row) != len(names):
            raise InputError(f"{source} line {line}: {len(row)} fields, the header has "
                             f"{len(names)}; one vote per line, comma-separated")
        get = {n: row[i].strip() for n, i in col.items()}
        subject, image, vote = get["subject"], get["image"], get["vote"]
        if not subject or not image:
            raise InputError(f"{source} line {line}: empty {'subject' if not subject else 'image'}; "
                             "every row names its subject and image")
        excluded = get.get("excluded", "")
        if excluded not in ("", "0", "1"):
            raise InputError(f"{source} line {line}: excluded is {excluded!r}; use 0 or 1")
        if vote == "":
            value = np.nan
        else:
            try:
                value = float(vote)
            except ValueError:
                value = None
            if value is None or not np.isfinite(value) or value != round(value) \
                    or not 0 <= value <= 5:
                raise InputError(f"{source} line {line}: vote {vote!r} is not an ACR vote; "
                                 "use a whole number 1-5 or 0-4 (empty = missing)")
        method = get.get("method", "")
        if method:
            if methods.setdefault(image, method) != method:
                raise InputError(f"{source} line {line}: image {image!r} has methods "
                                 f"{methods[image]!r} and {method!r}; give one method per image")
        subjects.setdefault(subject, len(subjects))
        images.setdefault(image, len(images))
        if excluded == "1":
            n_excluded += 1
            continue
        key = (subjects[subject], images[image])
        if key in cells:
            raise InputError(f"{source} line {line}: second vote of subject {subject!r} on "
                             f"image {image!r} (first on line {cells[key][1]}); keep one, or "
                             "mark the other excluded=1")
        cells[key] = (value, line)
    matrix = np.full((len(subjects), len(images)), np.nan)
    for (i, j), (value, _) in cells.items():
        matrix[i, j] = value
    if not np.any(~np.isnan(matrix)):
        raise InputError(f"{source} holds no vote; add rows subject,image,vote")
    try:
        scale = detect_vote_scale(matrix) if scale == "auto" else scale
        to_acr_scale(matrix, scale)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    return Votes(subjects=tuple(subjects), images=tuple(images), matrix=matrix, scale=scale,
                 methods=methods, n_excluded=n_excluded, source=source)


CI_NOTE = ("CI: Student t, MOS -/+ t(0.975, n-1) S / sqrt(n). The thesis's Eq. 30 as printed, "
           "(1 - 0.95) S / sqrt(n), is shown as epsilon for comparison: it is about 40 times "
           "narrower and is not a 95 % interval.")


def summarise_votes(votes, methods=None, screen=True, confidence=0.95):
    """MOS, confidence intervals, BT.500 screening and Table 6.4 grouping of ACR votes.

    Parameters
    ----------
    votes : Votes
        From :func:`read_votes`.
    methods : dict, optional
        ``image -> method``; updates ``votes.methods``.  Images without a
        method are left out of the grouping only.
    screen : bool
        Drop the subjects that :func:`holo2d.study.stats.bt500_screening`
        rejects before computing the MOS.
    confidence : float
        Level of the Student-t intervals.

    Returns
    -------
    dict
        ``scale``, ``n_subjects`` (with at least one usable vote),
        ``no_usable_vote`` (subjects whose every vote is excluded or empty),
        ``n_excluded`` (votes marked excluded),
        ``subjects`` (per subject: ``subject, n_votes, p, q, share,
        asymmetry, rejected``), ``rejected`` (names), ``images`` (per image:
        ``image, method, n, mos, std, ci_low, ci_high, half_width,
        epsilon_eq30, category``, MOS on 0-4), ``shares`` (Table 6.4 form,
        ``{}`` if no image has a method) and ``ci_note``.
    """
    acr = votes.acr04()
    scr = bt500_screening(acr)
    keep = ~scr.rejected if screen else np.ones(len(votes.subjects), bool)
    r = mos_ci(acr[keep], confidence=confidence)
    meth = {**votes.methods, **(methods or {})}
    images = []
    for j, image in enumerate(votes.images):
        n = int(r.n[j])
        images.append({"image": image, "method": meth.get(image), "n": n,
                       "mos": float(r.mos[j]), "std": float(r.std[j]),
                       "ci_low": float(r.ci_low[j]), "ci_high": float(r.ci_high[j]),
                       "half_width": float(r.half_width[j]),
                       "epsilon_eq30": float(r.epsilon_eq30[j]),
                       "category": ACR_LABELS[int(acr_category([r.mos[j]])[0])] if n else None})
    grouped = [row for row in images if row["method"] and row["n"]]
    shares = category_shares([g["mos"] for g in grouped], [g["method"] for g in grouped]) \
        if grouped else {}
    subjects = [{"subject": s, "n_votes": int(scr.n_votes[i]), "p": int(scr.p[i]),
                 "q": int(scr.q[i]), "share": float(scr.share[i]),
                 "asymmetry": float(scr.asymmetry[i]), "rejected": bool(scr.rejected[i])}
                for i, s in enumerate(votes.subjects)]
    usable = ~np.all(np.isnan(votes.matrix), axis=1)
    return {"source": votes.source, "scale": votes.scale, "n_subjects": int(usable.sum()),
            "no_usable_vote": [s for s, u in zip(votes.subjects, usable) if not u],
            "n_excluded": votes.n_excluded, "screened": bool(screen), "subjects": subjects,
            "rejected": [s["subject"] for s in subjects if s["rejected"]],
            "images": images, "shares": shares, "ci_note": CI_NOTE}
