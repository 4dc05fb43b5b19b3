"""Transcribe the thesis's Tables 6.1-6.10 from its text into package data.

Run from the repository root::

    python tools/transcribe_thesis_tables.py ../shared/thesis/thesis.txt \
        src/holo2d/study/data/thesis_tables.json

The tab-separated table rows of ``thesis.txt`` are parsed as printed (decimal
commas, the tables' own labels); nothing is corrected.  Each row also gets a
``key`` ``"<scene>|<method>|<focus>"`` so that rows of different tables that
name the same extraction can be joined: the labels differ between tables
("Composition16 - DAPBe - All" in Table 6.6 is "Composition1 - DAPBe(All)" in
Table 6.5; "Figure Back" is "Fig. Back").  Table 6.4 (percentages) and
Table 5.7 (extractions per sampled scene) are small and typed in below, from
the same text.  The checks at the end stop the script if a table does not
have the row count the thesis implies.
"""
from __future__ import annotations

import json
import re
import sys

SCENES = ("Fountain", "Dino2", "Composition1", "Plane129", "Demichelis_cut")
METHODS = ("DAPBe", "SSPBe", "SSPe", "VSBe")

#: Table 5.7, rows of the five scenes sampled in Table 5.8 (AVe is not tested)
TABLE_5_7 = {
    "Fountain": {"VSBe": 4, "SSPe": 4, "SSPBe": 4, "DAPBe": 1},
    "Dino2": {"VSBe": 3, "SSPe": 3, "SSPBe": 3, "DAPBe": 1},
    "Composition1": {"VSBe": 5, "SSPe": 5, "SSPBe": 5, "DAPBe": 1},
    "Plane129": {"VSBe": 1, "SSPe": 4, "SSPBe": 4, "DAPBe": 1},
    "Demichelis_cut": {"VSBe": 1, "SSPe": 1, "SSPBe": 1, "DAPBe": 1},
}

#: Table 6.4, percentages as printed ("VSBBe" in the print is VSBe)
TABLE_6_4 = {
    "SSPBe": {"Excellent": 0, "Good": 18, "Fair": 47, "Average and above": 65,
              "Poor": 35, "Bad": 0, "Below average": 35},
    "DAPBe": {"Excellent": 20, "Good": 0, "Fair": 40, "Average and above": 60,
              "Poor": 40, "Bad": 0, "Below average": 40},
    "SSPe": {"Excellent": 0, "Good": 6, "Fair": 18, "Average and above": 24,
             "Poor": 29, "Bad": 47, "Below average": 76},
    "VSBe": {"Excellent": 0, "Good": 0, "Fair": 0, "Average and above": 0,
             "Poor": 14, "Bad": 86, "Below average": 100},
}


def number(text):
    return float(text.strip().replace(",", "."))


def scene_of(label):
    for scene in SCENES:
        if label.startswith(scene.rstrip("0123456789")):
            return scene
    raise ValueError(f"no scene in {label!r}")


def focus_of(text):
    return re.sub(r"^Fig\. ", "Figure ", text.strip())


def key(scene, method, focus):
    return f"{scene}|{method}|{focus_of(focus)}"


def table_rows(lines, title, n_fields):
    """The tab-separated rows with ``n_fields`` fields after the line ``title``."""
    start = next(i for i, line in enumerate(lines) if line.startswith(title))
    rows = []
    for line in lines[start + 1:]:
        fields = line.split("\t")
        if len(fields) == n_fields and re.search(r"\d", fields[-1]):
            rows.append(fields)
        elif rows and line.strip() and not line.startswith(("Image", "Extraction", "Method")):
            break                      # first prose line after the table
    return rows


def main(src, dst):
    lines = open(src, encoding="utf-8").read().split("\n")
    out = {
        "source": "Thesis '2D Image Rendering for 3D Holoscopic Content using Disparity-Assisted "
                  "Patch Blending', chapter 6 (transcribed by tools/transcribe_thesis_tables.py)",
        "notes": [
            "Numbers as printed (decimal commas read as points). Normalised tables: MOS / 4; "
            "AQI, NIQE, BRISQUE min-max normalised over the 52 rows of Tables 6.6-6.9, with "
            "NIQE and BRISQUE inverted ((max - x) / (max - min)) so that 1 is best for all.",
            "Tables 6.1-6.3 omit Composition1-SSPBe-Hood (present in Tables 6.5 and 6.7); "
            "Table 6.9 omits Dino2-VSBe-Figure Front (present in Tables 6.3 and 6.5).",
            "Table 6.5's AQI column is printed in units of 1e-6 ('AQI (10^6)').",
        ],
        "table_5_7": TABLE_5_7,
        "table_6_4": TABLE_6_4,
    }
    mos_rows = []
    for table in ("6.1", "6.2", "6.3"):
        for image, method, focus, mos, eps in table_rows(lines, f"Table {table} - MOS", 5):
            mos_rows.append({"table": table, "scene": image, "method": method,
                             "focus": focus_of(focus), "key": key(image, method, focus),
                             "mos": number(mos), "epsilon": number(eps)})
    out["table_6_1_to_6_3"] = mos_rows

    raw = {}
    pattern = re.compile(r"^(\S+) - (\w+)\((.+)\)$")
    for fields in table_rows(lines, "Table 6.5 - Objective", 6):
        for col, metric in ((0, "niqe"), (2, "aqi"), (4, "brisque")):
            scene_label, method, focus = pattern.match(fields[col].strip()).groups()
            scene = scene_of(scene_label)
            k = key(scene, method, focus)
            raw.setdefault(k, {"scene": scene, "method": method, "focus": focus_of(focus),
                               "key": k})[metric] = number(fields[col + 1])
    out["table_6_5"] = list(raw.values())

    normalised = {}
    for table, method in (("6.6", "DAPBe"), ("6.7", "SSPBe"), ("6.8", "SSPe"), ("6.9", "VSBe")):
        rows = []
        for label, mos, aqi, niqe, brisque in table_rows(lines, f"Table {table} ", 5):
            scene_label, meth, focus = (part.strip() for part in label.split(" - "))
            assert meth == method, (table, label)
            scene = scene_of(scene_label)
            rows.append({"label": label.strip(), "scene": scene, "focus": focus_of(focus),
                         "key": key(scene, method, focus), "mos": number(mos),
                         "aqi": number(aqi), "niqe": number(niqe), "brisque": number(brisque)})
        normalised[method] = {"table": table, "rows": rows}
    out["tables_6_6_to_6_9"] = normalised

    printed = {}
    method = None
    for fields in table_rows(lines, "Table 6.10 ", 4):
        method = fields[0].strip() or method
        printed.setdefault(method, {})[fields[1].strip().lower()] = {
            "spearman": number(fields[2]), "pearson": number(fields[3])}
    out["table_6_10"] = printed

    # row counts the thesis implies (Table 5.7 for the five sampled scenes)
    expected = {m: sum(TABLE_5_7[s][m] for s in SCENES) for m in METHODS}
    counts = {m: len(normalised[m]["rows"]) for m in METHODS}
    assert counts == {**expected, "VSBe": expected["VSBe"] - 1}, counts
    assert len(mos_rows) == 52 and len(raw) == 53, (len(mos_rows), len(raw))
    assert all(len(r) == 7 for r in raw.values()), "Table 6.5 row without all three metrics"
    assert sum(len(v) for v in printed.values()) == 12
    with open(dst, "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1, ensure_ascii=False)
        fh.write("\n")
    print(f"wrote {dst}: Tables 6.1-6.3 {len(mos_rows)} rows, 6.5 {len(raw)}, "
          f"6.6-6.9 {counts}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
