"""Statistics of the study (holo2d.study.stats, .votes, .thesis): thesis §5.2, §6.1-§6.2."""
import math

import numpy as np
import pytest
from scipy import stats as st

from holo2d.errors import InputError
from holo2d.study import stats
from holo2d.study.thesis import (OMITTED_SSPBE_KEY, OMITTED_VSBE_KEY, THESIS_METHODS,
                                 normalised_rows, omitted_vsbe_row, recompute_table_6_4,
                                 recompute_table_6_10, thesis_tables)
from holo2d.study.votes import parse_votes, read_votes, summarise_votes


# --------------------------------------------------------------------------- MOS and CI

def test_mos_ci_hand_computed():
    # votes 4, 3, 3, 2: MOS 3, S = sqrt(2/3), t(0.975, 3) = 3.182446
    r = stats.mos_ci([[4], [3], [3], [2]])
    s = math.sqrt(2 / 3)
    assert r.mos[0] == 3.0 and r.n[0] == 4
    assert r.std[0] == pytest.approx(s)
    assert r.half_width[0] == pytest.approx(3.182446305 * s / 2, rel=1e-8)
    assert (r.ci_low[0], r.ci_high[0]) == pytest.approx((3 - 1.2992283, 3 + 1.2992283))
    # thesis Eq. 30 as printed: (1 - alpha) sigma / sqrt(n)
    assert r.epsilon_eq30[0] == pytest.approx(0.05 * s / 2)


def test_mos_ci_missing_votes_are_not_invented():
    votes = np.array([[4, 0], [2, np.nan], [np.nan, 1], [3, np.nan]], float)
    r = stats.mos_ci(votes)
    assert list(r.n) == [3, 2]
    assert r.mos == pytest.approx([3.0, 0.5])
    assert r.std[1] == pytest.approx(math.sqrt(0.5))
    assert r.half_width[1] == pytest.approx(12.7062047 * math.sqrt(0.5) / math.sqrt(2))
    one = stats.mos_ci([[2.0], [np.nan]])
    assert one.mos[0] == 2 and math.isnan(one.half_width[0])
    none = stats.mos_ci([[np.nan]])
    assert none.n[0] == 0 and math.isnan(none.mos[0])


def test_vote_scales():
    assert stats.detect_vote_scale([0, 2, 4]) == "0-4"
    assert stats.detect_vote_scale([1, 5, np.nan]) == "1-5"
    assert stats.detect_vote_scale([1, 2, 3]) == "1-5"          # ambiguous -> P.910 1-5
    assert list(stats.to_acr_scale([1, 5, 3])) == [0, 4, 2]
    assert list(stats.to_acr_scale([1, 4], scale="0-4")) == [1, 4]
    with pytest.raises(InputError, match="both 0 and 5"):
        stats.detect_vote_scale([0, 5])
    with pytest.raises(InputError, match="whole numbers"):
        stats.to_acr_scale([2.5])
    with pytest.raises(InputError, match="outside the 1-5"):
        stats.to_acr_scale([0, 3], scale="1-5")


# --------------------------------------------------------------------------- BT.500

def _bt500_by_the_book(votes):
    """Loop form of ITU-R BT.500 Annex 2 §2.3.1 (reference for the vectorised code)."""
    n_sub, n_img = votes.shape
    p = np.zeros(n_sub, int)
    q = np.zeros(n_sub, int)
    for j in range(n_img):
        col = votes[:, j]
        ok = ~np.isnan(col)
        u = col[ok]
        if u.size < 2 or u.std() == 0:
            continue
        mean, s = u.mean(), u.std(ddof=1)
        beta2 = st.kurtosis(u, fisher=False, bias=True)
        k = 2.0 if 2 <= beta2 <= 4 else math.sqrt(20)
        for i in range(n_sub):
            if ok[i] and col[i] >= mean + k * s:
                p[i] += 1
            if ok[i] and col[i] <= mean - k * s:
                q[i] += 1
    n_votes = (~np.isnan(votes)).sum(axis=1)
    rejected = [(pi + qi) / ni > 0.05 and abs(pi - qi) / (pi + qi) < 0.3 if pi + qi else False
                for pi, qi, ni in zip(p, q, n_votes)]
    return p, q, np.array(rejected)


def _panel(seed, n_sub=20, n_img=40):
    rng = np.random.default_rng(seed)
    quality = rng.uniform(0.5, 3.5, n_img)
    votes = np.clip(np.round(quality + rng.normal(0, 0.45, (n_sub, n_img))), 0, 4)
    return rng, votes


def test_bt500_rejects_a_random_voter_and_keeps_consistent_ones():
    rng, votes = _panel(1)
    random_voter = rng.integers(0, 5, votes.shape[1]).astype(float)
    lenient = np.clip(votes[0] + 1, 0, 4)                     # consistent offset: kept
    votes = np.vstack([votes, random_voter, lenient])
    r = stats.bt500_screening(votes)
    assert r.rejected[20]
    assert not r.rejected[:20].any() and not r.rejected[21]
    assert r.share[20] > 0.05 and r.asymmetry[20] < 0.3
    p, q, rejected = _bt500_by_the_book(votes)
    assert np.array_equal(r.p, p) and np.array_equal(r.q, q)
    assert np.array_equal(r.rejected, rejected)


def test_bt500_matches_the_recommendation_with_missing_votes():
    rng, votes = _panel(7, n_sub=15, n_img=25)
    votes[rng.random(votes.shape) < 0.15] = np.nan
    votes[3] = rng.integers(0, 5, votes.shape[1])
    r = stats.bt500_screening(votes)
    p, q, rejected = _bt500_by_the_book(votes)
    assert np.array_equal(r.p, p) and np.array_equal(r.q, q)
    assert np.array_equal(r.rejected, rejected)
    assert np.array_equal(r.n_votes, (~np.isnan(votes)).sum(axis=1))


def test_bt500_kurtosis_switches_the_threshold():
    # nine votes 2 and one 4: beta2 = 8.1 (not normal) -> k = sqrt(20), 4 is no outlier,
    # although it lies beyond mean + 2 S (2.2 + 1.26)
    votes = np.array([[2.0]] * 9 + [[4.0]])
    r = stats.bt500_screening(votes)
    assert not r.normal[0] and r.p.sum() == 0
    # an image where everybody agrees has no outliers
    assert stats.bt500_screening(np.full((5, 1), 3.0)).p.sum() == 0


# --------------------------------------------------------------------------- Table 6.4

def test_acr_categories_round_half_up():
    assert list(stats.acr_category([0, 0.49, 0.5, 1.49, 1.5, 2.49, 2.5, 3.49, 3.5, 4])) == \
        [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]


def test_table_6_4_recomputed_from_the_mos_tables():
    printed = thesis_tables()["table_6_4"]
    shares = recompute_table_6_4()
    assert list(shares) == list(printed)
    assert {m: s["n"] for m, s in shares.items()} == {"SSPBe": 17, "DAPBe": 5, "SSPe": 17,
                                                      "VSBe": 14}
    for method, row in printed.items():
        for category, percent in row.items():
            assert round(100 * shares[method][category]) == percent, (method, category)


def test_category_shares_simple():
    s = stats.category_shares([3.9, 2.0, 0.2, 1.0], ["a", "a", "b", "b"])
    assert s["a"]["Excellent"] == 0.5 and s["a"]["Fair"] == 0.5
    assert s["a"]["Average and above"] == 1.0
    assert s["b"]["Poor"] == 0.5 and s["b"]["Bad"] == 0.5 and s["b"]["Below average"] == 1.0


# --------------------------------------------------------------------------- normalisation

def test_minmax_normalise():
    assert list(stats.minmax_normalise([2, 4, 6])) == [0, 0.5, 1]
    assert list(stats.minmax_normalise([2, 4, 6], lower_is_better=True)) == [1, 0.5, 0]
    assert list(stats.minmax_normalise([0, 2, 4], lo=0, hi=4)) == [0, 0.5, 1]
    assert list(stats.minmax_normalise([3, 3])) == [0.5, 0.5]
    assert np.isnan(stats.minmax_normalise([1, np.nan, 3])[1])


def test_normalisation_reproduces_tables_6_6_to_6_9_from_table_6_5():
    """Min-max over the 52 rows, NIQE/BRISQUE inverted, MOS / 4: the printed Tables 6.6-6.9."""
    t = thesis_tables()
    raw = {r["key"]: r for r in t["table_6_5"]}
    mos = {r["key"]: r["mos"] for r in t["table_6_1_to_6_3"]}
    rows = [r for m in THESIS_METHODS for r in normalised_rows(m)]
    for metric in ("aqi", "niqe", "brisque"):
        norm = stats.minmax_normalise([raw[r["key"]][metric] for r in rows],
                                      lower_is_better=stats.QUALITY_SIGN[metric] < 0)
        # printed 3 decimals of scores printed with 2 decimals: within 0.002
        assert np.max(np.abs(norm - [r[metric] for r in rows])) < 0.002, metric
    for r in rows:
        if r["key"] != OMITTED_SSPBE_KEY:
            assert abs(mos[r["key"]] / 4 - r["mos"]) <= 0.0026, r["key"]


# --------------------------------------------------------------------------- correlations

def test_correlation_equals_scipy_and_bootstrap_is_seeded():
    rng = np.random.default_rng(3)
    x = rng.normal(size=30)
    y = x + rng.normal(size=30)
    c = stats.correlation(x, y, n_boot=500, seed=5)
    assert c.pearson == pytest.approx(st.pearsonr(x, y).statistic, abs=1e-12)
    assert c.pearson_p == pytest.approx(st.pearsonr(x, y).pvalue)
    assert c.spearman == pytest.approx(st.spearmanr(x, y).statistic, abs=1e-12)
    assert c.spearman_p == pytest.approx(st.spearmanr(x, y).pvalue)
    assert c.pearson_ci[0] < c.pearson < c.pearson_ci[1]
    assert c.spearman_ci[0] < c.spearman < c.spearman_ci[1]
    assert c == stats.correlation(x, y, n_boot=500, seed=5)
    assert c.pearson_ci != stats.correlation(x, y, n_boot=500, seed=6).pearson_ci
    # the interval is the percentile interval of paired resamples with that generator
    idx = np.random.default_rng(5).integers(0, 30, size=(500, 30))
    boot = [st.pearsonr(x[i], y[i]).statistic for i in idx]
    assert c.pearson_ci == pytest.approx(tuple(np.percentile(boot, [2.5, 97.5])))


def test_correlation_undefined_cases():
    c = stats.correlation([1, 2], [2, 1])
    assert c.n == 2 and math.isnan(c.pearson) and math.isnan(c.spearman)
    c = stats.correlation([1, 2, 3], [5, 5, 5])
    assert math.isnan(c.pearson) and math.isnan(c.pearson_ci[0])
    c = stats.correlation([1, 2, np.nan, 4, 5], [1, 3, 2, np.nan, 6], n_boot=0)
    assert c.n == 3 and math.isnan(c.pearson_ci[0])


def test_rank_ties():
    assert list(stats.rank([3, 1, 3, 2])) == [3.5, 1, 3.5, 2]
    assert list(stats.rank([3, 1, 3, 2], ties="row-order")) == [3, 1, 4, 2]
    with pytest.raises(InputError):
        stats.rank([1], ties="dense")


# --------------------------------------------------------------------------- thesis tables

def test_thesis_tables_have_the_row_counts_of_the_thesis():
    t = thesis_tables()
    # Table 5.7, for the five scenes sampled in Table 5.8
    expected = {m: sum(s[m] for s in t["table_5_7"].values()) for m in THESIS_METHODS}
    assert expected == {"DAPBe": 5, "SSPBe": 17, "SSPe": 17, "VSBe": 14}
    counts = {m: len(normalised_rows(m)) for m in THESIS_METHODS}
    # Table 6.9 prints 13 VSBe rows: Dino2 "Figure Front" (Table 6.3, MOS 0.00) is missing
    assert counts == {"DAPBe": 5, "SSPBe": 17, "SSPe": 17, "VSBe": 13}
    assert sum(counts.values()) == 52                      # "52 test images" (§5.1.3)
    assert len(normalised_rows("VSBe", include_omitted=True)) == 14
    by_table = {}
    for r in t["table_6_1_to_6_3"]:
        by_table[r["table"]] = by_table.get(r["table"], 0) + 1
    assert by_table == {"6.1": 17, "6.2": 15, "6.3": 20}
    keys = {r["key"] for r in t["table_6_5"]}
    assert len(t["table_6_5"]) == 53                       # Table 6.5 lists both omissions
    assert {OMITTED_VSBE_KEY, OMITTED_SSPBE_KEY} <= keys
    assert OMITTED_SSPBE_KEY not in {r["key"] for r in t["table_6_1_to_6_3"]}
    assert sum(len(v) for v in t["table_6_10"].values()) == 12
    all_rows = [r["key"] for m in THESIS_METHODS for r in normalised_rows(m)]
    assert len(set(all_rows)) == 52 and set(all_rows) <= keys


def test_thesis_tables_spot_values():
    """A few cells typed by hand from thesis.txt, against the parsed transcription."""
    def row(method, label):
        return next(r for r in normalised_rows(method) if r["label"] == label)
    r = row("SSPe", "Composition10 - SSPe - Spiderman")
    assert (r["mos"], r["aqi"], r["niqe"], r["brisque"]) == (0.086, 1.0, 1.0, 0.997)
    r = row("DAPBe", "Fountain - DAPBe - All")
    assert (r["mos"], r["aqi"], r["niqe"], r["brisque"]) == (0.961, 0.551, 0.331, 0.644)
    r = row("VSBe", "Plane129 - VSBe - Plane")
    assert (r["mos"], r["aqi"], r["niqe"], r["brisque"]) == (0.0, 0.067, 0.302, 0.0)
    raw = {x["key"]: x for x in thesis_tables()["table_6_5"]}
    assert raw["Plane129|SSPBe|Propeller"]["aqi"] == 366.956
    assert raw["Dino2|VSBe|Figure Front"] == {**raw["Dino2|VSBe|Figure Front"], "niqe": 16.81,
                                              "aqi": 1.40, "brisque": 102.48}
    printed = thesis_tables()["table_6_10"]
    assert printed["VSBe"]["niqe"] == {"spearman": -0.37, "pearson": 0.36}
    assert printed["DAPBe"]["niqe"] == {"spearman": 0.80, "pearson": 0.84}


#: Pearson of Table 6.10 recomputed on the printed Tables 6.6-6.9 (thesis sign convention)
PEARSON_FROM_PRINTED_TABLES = {
    ("DAPBe", "aqi"): 0.46, ("DAPBe", "niqe"): 0.84, ("DAPBe", "brisque"): -0.09,
    ("SSPBe", "aqi"): 0.44, ("SSPBe", "niqe"): 0.61, ("SSPBe", "brisque"): -0.29,
    ("SSPe", "aqi"): -0.13, ("SSPe", "niqe"): 0.62, ("SSPe", "brisque"): -0.37,
    ("VSBe", "aqi"): 0.13, ("VSBe", "niqe"): -0.26, ("VSBe", "brisque"): -0.43,
    ("overall", "aqi"): 0.11, ("overall", "niqe"): 0.12, ("overall", "brisque"): -0.44,
}


def test_recomputed_table_6_10_pearson_pinned():
    rows = recompute_table_6_10()
    got = {(r["method"], r["metric"]): round(r["pearson"], 2) for r in rows}
    assert got == PEARSON_FROM_PRINTED_TABLES
    # against the print: SSPe BRISQUE and the three VSBe Pearson cells differ (docs/study.md)
    mismatched = {k for k, v in got.items()
                  if k[0] != "overall" and v != thesis_tables()["table_6_10"][k[0]][k[1]]["pearson"]}
    assert mismatched == {("SSPe", "brisque"), ("VSBe", "aqi"), ("VSBe", "niqe"),
                          ("VSBe", "brisque")}


def test_recomputed_table_6_10_equals_direct_scipy():
    rows = {(r["method"], r["metric"]): r for r in recompute_table_6_10()}
    for method in THESIS_METHODS:
        t = normalised_rows(method)
        mos = [r["mos"] for r in t]
        for metric in ("aqi", "niqe", "brisque"):
            y = np.array([r[metric] for r in t])
            y = y if metric == "aqi" else 1 - y
            assert rows[method, metric]["pearson"] == pytest.approx(st.pearsonr(mos, y)[0])
            assert rows[method, metric]["spearman"] == pytest.approx(st.spearmanr(mos, y)[0])


def test_quality_orientation_flips_niqe_and_brisque():
    thesis = recompute_table_6_10()
    quality = recompute_table_6_10(orientation="quality")
    for a, b in zip(thesis, quality):
        sign = 1 if a["metric"] == "aqi" else -1
        assert b["pearson"] == pytest.approx(sign * a["pearson"])
        assert b["spearman"] == pytest.approx(sign * a["spearman"])


def test_best_reproduction_of_table_6_10():
    """The causes stated in docs/study.md: omitted VSBe row, rounding ties, two misprints."""
    printed = thesis_tables()["table_6_10"]
    rows = recompute_table_6_10(source="raw", include_omitted=True, ties="row-order")
    spearman_off = {(r["method"], r["metric"]) for r in rows if r["method"] != "overall"
                    and round(r["spearman"], 2) != printed[r["method"]][r["metric"]]["spearman"]}
    pearson_off = {(r["method"], r["metric"]) for r in rows if r["method"] != "overall"
                   and round(r["pearson"], 2) != printed[r["method"]][r["metric"]]["pearson"]}
    assert spearman_off == set()
    assert pearson_off == {("SSPe", "brisque"), ("VSBe", "niqe")}
    # averaged ties instead: the two NIQE cells with rounding ties (and VSBe NIQE) differ
    rows = recompute_table_6_10(source="raw", include_omitted=True)
    spearman_off = {(r["method"], r["metric"]) for r in rows if r["method"] != "overall"
                    and round(r["spearman"], 2) != printed[r["method"]][r["metric"]]["spearman"]}
    assert spearman_off == {("DAPBe", "niqe"), ("SSPBe", "niqe"), ("VSBe", "niqe")}
    # no value of the omitted row's NIQE gives the printed positive VSBe Pearson (+0.36)
    base = normalised_rows("VSBe")
    mos = [r["mos"] for r in base] + [0.0]
    for v in np.linspace(-0.5, 1.5, 81):
        niqe = [1 - r["niqe"] for r in base] + [1 - v]
        assert st.pearsonr(mos, niqe)[0] < 0.1


def test_omitted_vsbe_row_normalisation():
    r = omitted_vsbe_row()
    assert r["mos"] == 0.0
    assert r["niqe"] == pytest.approx((17.52 - 16.81) / (17.52 - 12.94))
    assert r["brisque"] == pytest.approx((94.82 - 102.48) / (94.82 - 24.99))
    assert r["aqi"] < 0


def test_printed_epsilon_fits_no_single_formula():
    """Tables 6.1-6.3: no factor k gives every printed epsilon as k * S / sqrt(32).

    MOS = m / 32 fixes the range of the sample S of 32 whole votes (smallest:
    votes on two neighbouring categories; largest: only 0 and 4).  Eq. 30 as
    printed (k = 0.05) would print 0.00 everywhere.
    """
    n = 32
    k_lo, k_hi = 0.0, math.inf
    for r in thesis_tables()["table_6_1_to_6_3"]:
        m = round(r["mos"] * n)
        frac = m / n - m // n
        s_min = math.sqrt(frac * (1 - frac) * n / (n - 1))
        s_max = math.sqrt(m / n * (4 - m / n) * n / (n - 1))
        if r["epsilon"] == 0 or s_min == 0:
            continue
        k_lo = max(k_lo, (r["epsilon"] - 0.005) * math.sqrt(n) / s_max)
        k_hi = min(k_hi, (r["epsilon"] + 0.005) * math.sqrt(n) / s_min)
        assert 0.05 * s_max / math.sqrt(n) < 0.02        # Eq. 30 literal: at most 0.02
    assert k_lo > k_hi                                     # empty: no common factor


# --------------------------------------------------------------------------- votes CSV

GOOD = """subject,image,vote,excluded
s1,a,5,0
s1,b,3,
s2,a,4,0
s2,b,,0
s3,a,1,1
s3,b,2,0
"""


def test_read_votes(tmp_path):
    path = tmp_path / "votes.csv"
    path.write_text(GOOD, encoding="utf-8")
    v = read_votes(path)
    assert v.subjects == ("s1", "s2", "s3") and v.images == ("a", "b")
    assert v.scale == "1-5" and v.n_excluded == 1
    m = v.matrix
    assert m[0].tolist() == [5, 3] and m[1, 0] == 4
    assert np.isnan(m[1, 1]) and np.isnan(m[2, 0]) and m[2, 1] == 2   # missing, excluded
    assert np.allclose(v.acr04()[0], [4, 2])
    summary = summarise_votes(v, methods={"a": "X", "b": "Y"}, screen=False)
    img = {r["image"]: r for r in summary["images"]}
    assert img["a"]["n"] == 2 and img["a"]["mos"] == 3.5
    assert img["b"]["n"] == 2 and img["b"]["mos"] == 1.5
    assert summary["shares"]["X"]["Excellent"] == 1.0   # 3.5 rounds up
    assert summary["shares"]["Y"]["Fair"] == 1.0


def test_read_votes_0_4_and_method_column():
    v = parse_votes("image,subject,vote,method\nx,s1,0,dapbe\nx,s2,4,dapbe\ny,s1,2,sspe\n")
    assert v.scale == "0-4" and v.methods == {"x": "dapbe", "y": "sspe"}
    assert v.matrix[:, 0].tolist() == [0, 4]
    assert parse_votes("subject,image,vote\ns,x,3\n", scale="0-4").acr04()[0, 0] == 3


@pytest.mark.parametrize("text, message", [
    ("", "is empty"),
    ("subject,image\ns1,a\n", "header lacks vote"),
    ("subject,image,vote,vote\ns,a,1,1\n", "appears twice"),
    ("subject,image,vote\ns1,a,x\n", "line 2: vote 'x' is not an ACR vote"),
    ("subject,image,vote\ns1,a,2.5\n", "not an ACR vote"),
    ("subject,image,vote\ns1,a,6\n", "not an ACR vote"),
    ("subject,image,vote\ns1,a,0\ns2,a,5\n", "both 0 and 5"),
    ("subject,image,vote\ns1,a,3\ns1,a,4\n", "line 3: second vote of subject 's1'"),
    ("subject,image,vote,excluded\ns1,a,3,yes\n", "excluded is 'yes'"),
    ("subject,image,vote\ns1,a\n", "line 2: 2 fields"),
    ("subject,image,vote\n,a,3\n", "empty subject"),
    ("subject,image,vote\ns1,a,\n", "holds no vote"),
    ("subject,image,vote,method\ns1,a,3,m1\ns2,a,3,m2\n", "has methods"),
])
def test_votes_errors_are_one_line(text, message):
    with pytest.raises(InputError, match=message) as exc:
        parse_votes(text, source="v.csv")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("v.csv")


def test_votes_file_errors(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_votes(tmp_path / "none.csv")
    bad = tmp_path / "latin1.csv"
    bad.write_bytes("subject,image,vote\nJos\xe9,a,3\n".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8"):
        read_votes(bad)
    with pytest.raises(InputError, match="unknown vote scale"):
        parse_votes("subject,image,vote\ns,a,3\n", scale="1-10")
