"""The claims' verdict rules by hand, and the report on run folders it did not write."""

import dataclasses
import json
import shutil

import numpy as np
import pytest
from scipy import stats as sps

from cpgjax import claims, rbfn, report, run, stats

ABOVE = claims.Claim("6", "alternating", "EA above 1000", "above", "ea", value=1000)
NEAR = claims.Claim("7", "alternating_noisy", "EA ≈ 1200", "near", "ea", value=1200, margin=0.2)
LESS = claims.Claim("5a", "nominal_fixed", "EA below PI^BB", "less", "ea", "pibb")
EQUAL = claims.Claim("5b", "nominal", "EA matches PI^BB", "equal", "ea", "pibb", margin=0.2)


@pytest.mark.parametrize(
    "claim,finals,verdict",
    [
        # 1200 ± t(0.975, 2) 50 / sqrt(3) = 1200 ± 124: wholly above 1000
        (ABOVE, {"ea": [1150, 1200, 1250]}, "reproduced (provisional)"),
        (ABOVE, {"ea": [750, 800, 850]}, "not reproduced (provisional)"),  # 800 ± 124
        (ABOVE, {"ea": [1100, 1200, 1300]}, "undecided (provisional)"),  # 1200 ± 248
        (ABOVE, {"ea": np.linspace(1050, 1150, 10)}, "reproduced"),  # 10 seeds: not provisional
        (NEAR, {"ea": np.linspace(1150, 1250, 10)}, "reproduced"),
        (NEAR, {"ea": np.linspace(500, 600, 10)}, "not reproduced"),
        (LESS, {"ea": [100, 110, 120], "pibb": [1000, 1010, 1020]}, "reproduced (provisional)"),
        (LESS, {"ea": [1000, 1010, 1020], "pibb": [100, 110, 120]}, "not reproduced (provisional)"),
        (
            EQUAL,
            {"ea": np.linspace(990, 1010, 10), "pibb": np.linspace(995, 1015, 10)},
            "reproduced",
        ),  # noqa: E501
        (
            EQUAL,
            {"ea": np.linspace(400, 420, 10), "pibb": np.linspace(995, 1015, 10)},
            "not reproduced",
        ),  # noqa: E501
        (ABOVE, {"pibb": [1, 2]}, None),  # the claim's strategy did not train
        (ABOVE, {"ea": [1500]}, "undecided (provisional)"),  # one seed: no interval
    ],
)
def test_verdicts_by_their_rules(claim, finals, verdict):
    row = claims.judge(claim, {k: np.asarray(v, float) for k, v in finals.items()})
    assert (row and row["verdict"]) == verdict


def test_one_run_reading_by_hand():
    # 1200 ± t(0.975, 2) 50 sqrt(1 + 1/3) = 1200 ± 248.4: the mean is above 1000, one run is not
    row = claims.judge(ABOVE, {"ea": np.array([1150.0, 1200, 1250])}, authors=960.0)
    half = sps.t.ppf(0.975, 2) * 50 * np.sqrt(4 / 3)
    assert stats.prediction([1150.0, 1200, 1250]) == pytest.approx(half, rel=1e-12)
    one = row["one_run"]
    assert one["half"] == pytest.approx(half, rel=1e-12) and 248 < half < 249
    assert row["verdict"] == "reproduced (provisional)"
    assert one["verdict"] == "undecided (provisional)"
    assert (one["as_claimed"], one["of"], one["authors_inside"]) == (3, 3, True)
    assert (
        claims.judge(ABOVE, {"ea": np.array([1150.0, 1200, 1250])}, 940.0)["one_run"][
            "authors_inside"
        ]
        is False
    )  # 1200 - 248.4 = 951.6
    # a difference: every pair of an A seed and a B seed; 3 of the 4 have A below B
    row = claims.judge(LESS, {"ea": np.array([1.0, 5]), "pibb": np.array([2.0, 6])})
    assert (row["one_run"]["as_claimed"], row["one_run"]["of"]) == (3, 4)  # 1-2, 1-6, 5-6
    va = vb = 8.0 * 1.5  # sample variance 8, times 1 + 1/2
    df = (va + vb) ** 2 / (va**2 + vb**2)
    assert row["one_run"]["half"] == pytest.approx(sps.t.ppf(0.975, df) * np.sqrt(va + vb))
    assert row["one_run"]["authors_inside"] is None


def test_locomotion_is_read_on_the_evaluated_velocity():
    loco = next(c for c in claims.CLAIMS if "locomotion" in c.text)
    assert loco.measure == "velocity"
    # returns of 3-65 at about half a metre a second: the run moves; one seed near standstill
    row = claims.judge(loco, {"pibb": np.array([0.44, 0.51, 0.47, 0.05])})
    assert row["verdict"] == "undecided (provisional)"  # 0.37 ± 0.34
    assert (row["one_run"]["as_claimed"], row["one_run"]["of"]) == (1, 4)


def test_welch_interval_by_hand():
    a, b = np.array([1.0, 2, 3]), np.array([2.0, 4, 6])
    va, vb = 1.0 / 3, 4.0 / 3  # sample variances over n = 3
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 2)
    half = sps.t.ppf(0.975, df) * np.sqrt(va + vb)
    d = stats.difference(a, b)
    assert d["mean"] == -2.0 and d["n"] == [3, 3]
    assert d["ci95"] == pytest.approx(half, rel=1e-12) and 3.9 < half < 4.3


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "alternating_noisy"
    args = ["alternating_noisy", "--generations", "2", "--steps", "10", "--seeds", "2",
            "--eval-episodes", "1", "--quiet", "--backend", "mujoco",
            "--out", str(out)]  # fmt: skip
    assert run.main(args) == 0
    return out


def test_report_decides_each_claim_of_a_run(finished, tmp_path):
    assert report.main([str(finished.parent), "--out", str(tmp_path / "rep"), "--no-sweep",
                        "--no-render"]) == 0  # fmt: skip
    md = (tmp_path / "rep" / "results.md").read_text()
    rows = [line for line in md.splitlines() if line.startswith("| 7 |")]
    assert len(rows) == 4 and all("`alternating_noisy`" in r for r in rows)
    assert all("(provisional)" in r and "| 2 |" in r for r in rows)
    # the locomotion claim on the final evaluation's velocity (two decimals, m/s)
    (loco,) = [r for r in rows if "locomotion" in r]
    cells = [c.strip() for c in loco.split("|")[1:-1]]
    assert "m/s" in cells[1] and "." in cells[4] and cells[9].endswith("of 2 seeds")
    assert "| 1140 against 51 (−39 at epoch 150) |" in md  # both authors' runs
    assert "| 5a | EA (fixed centres) below PI^BB | no run yet | 0 |" in md
    assert "| undecided | | | | EA 558 (20 % / σ 0.02 mutation) |" in md  # PI^BB's: not logged
    assert (tmp_path / "rep" / "fig7_alternating_noisy.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "change,words",
    [
        (lambda s: dict(s, written_by_a_newer_cpgjax="abc"), None),  # a key it does not know
        (lambda s: dict(s, steps="abc"), "steps='abc' is not int"),
        (lambda s: dict(s, algorithms=[]), "'algorithms' is not an object of strategies"),
        (lambda s: {**s, "algorithms": {"ea": {"evaluation": [{"cpg_set": 3}]}}}, "cpg_set=3"),
        (lambda s: dict(s, device=5), "device=5 is not str"),
    ],
)
def test_report_on_an_odd_summary(finished, tmp_path, capsys, change, words):
    runs = tmp_path / "runs"
    shutil.copytree(finished, runs / finished.name)
    path = runs / finished.name / "summary.json"
    path.write_text(json.dumps(change(json.loads(path.read_text()))))
    code = report.main([str(runs), "--no-sweep", "--no-render"])
    err = capsys.readouterr().err.strip()
    if words is None:
        assert code == 0, err
    else:
        assert code == 2 and words in err and len(err.splitlines()) == 1, err


def test_the_same_run_on_two_engines_is_compared(finished, tmp_path):
    """A run and its copy said to be trained on MuJoCo Warp: the same numbers agree; numbers
    moved by 1000 differ (the interval of the difference is far from 0)."""
    from cpgjax import folders

    runs = tmp_path / "runs"
    for name in ("c", "w"):
        shutil.copytree(finished, runs / name)
    config = runs / "w" / "config.json"
    data = json.loads(config.read_text())
    for m in data["members"]:
        m["backend"] = "warp"
    config.write_text(json.dumps(data))
    lines = report.engines_table(report.discover([runs]))
    rows = [line for line in lines if line.startswith("| `")]
    assert len(rows) == 2 and all(r.endswith("| agree |") for r in rows), lines
    assert "`c` (mujoco) | `w` (warp) | ea | 2 |" in rows[0]
    metrics = folders.RunFolder(runs / "w").metrics_file
    text = metrics.read_text().splitlines()
    cols = text[0].split(",")
    moved = [text[0]]
    for line in text[1:]:
        cells = line.split(",")
        cells[cols.index("best")] = str(float(cells[cols.index("best")]) + 1000 + len(moved))
        moved.append(",".join(cells))
    metrics.write_text("\n".join(moved) + "\n")
    rows = [x for x in report.engines_table(report.discover([runs])) if x.startswith("| `")]
    assert all(r.endswith("| differ |") for r in rows), rows


def test_a_reading_of_the_ea_alone_is_judged_against_the_pibb_trained_for_it(finished):
    """An EA-only run (a reading that changes the EA alone) takes PI^BB from the run that
    trains it the same way, and says so; a switch PI^BB reads, other seeds or another
    engine leave none to take."""
    (r,) = report.discover([finished.parent])
    (ea,) = [m for m in r.members if m.strategy == "ea"]
    alone = dataclasses.replace(r, label="ea_alone", members=(ea,),
                                best={"ea": r.best["ea"] + 1000})  # fmt: skip
    (claim,) = [c for c in claims.CLAIMS if c.text == "EA beats PI^BB under noise"]
    (row,) = [x for x in report.claims_table([alone, r]) if "`ea_alone`" in x and "beats" in x]
    x = claims.judge(claim, {"ea": alone.final("ea"), "pibb": r.final("pibb")})
    assert "(PI^BB from `alternating_noisy`)" in row and f"| {report._ci(x['diff'])} |" in row

    def lender(**change):
        m = dataclasses.replace(ea, **change.pop("member", {}))
        return report._lender(claim, dataclasses.replace(alone, members=(m,), **change), [r])

    def reading(**switch):
        return {"protocol": dataclasses.replace(ea.protocol, **switch)}

    assert lender(member=reading(selection="proportional")) is r  # the EA's own switch
    assert lender(member=reading(noise="state")) is None  # one PI^BB reads
    assert lender(member={"backend": "warp"}) is None
    assert lender(run=dataclasses.replace(r.run, seeds=3)) is None
    assert not any("`ea_alone`" in x for x in report.claims_table([alone]) if "| 7 | EA beats" in x)


def test_the_gait_shown_is_the_paper_run_or_the_best_finished_one(finished):
    (r,) = report.discover([finished.parent])
    better = dataclasses.replace(r, experiment="other", best={"ea": r.best["ea"] + 1000})
    worse = dataclasses.replace(r, experiment="another")
    assert report.gait_runs([worse, better]) == {r.body: better}
    assert report.gait_runs([better, r, worse]) == {r.body: r}  # alternating_noisy first
    assert report.gait_runs([worse, dataclasses.replace(better, summary=None)]) == {r.body: worse}


def test_the_paper_comparisons_are_judged_on_other_bodies(finished):
    (r,) = report.discover([finished.parent])

    def on_walker(network):
        ms = tuple(dataclasses.replace(m, body="walker2d", network=network) for m in r.members)
        return dataclasses.replace(r, experiment="walker2d_alternating_noisy", members=ms)

    own, paper = on_walker(rbfn.Network(weight_std=0.1)), on_walker(rbfn.Network())
    rows = [x for x in report.body_comparisons([own, paper]) if x.startswith("| 7 ")]
    (claim,) = [c for c in claims.CLAIMS if c.text == "EA beats PI^BB under noise"]
    x = claims.judge(claim, own.measure(claim))
    assert rows == [rows[0]] and f"| {x['verdict']} |" in rows[0]  # paper-init: left out
    assert "(provisional)" in x["verdict"] and "| 2 |" in rows[0]


def test_speed_is_timed_on_the_last_host_and_per_program(finished, tmp_path):
    """Runs with the same wall times were timed together: a second run (other numbers) adds
    its env steps, a copy (a shared member: the same curve) adds none; a run on a host
    recorded from generation 1 on is timed on generation 2 alone."""
    from cpgjax import folders

    runs = tmp_path / "runs"
    for name in ("a", "b", "copy", "c"):
        shutil.copytree(finished, runs / name)
    metrics = folders.RunFolder(runs / "b").metrics_file
    text = metrics.read_text().splitlines()
    best = text[0].split(",").index("best")
    rows = [text[0]] + [",".join(x if i != best else str(float(x) + 1) for i, x in
                                 enumerate(line.split(","))) for line in text[1:]]  # fmt: skip
    metrics.write_text("\n".join(rows) + "\n")
    path = runs / "c" / "summary.json"
    s = json.loads(path.read_text())
    s["versions"] = [*s["versions"], dict(s["versions"][-1], cpu="X", from_generation=1)]
    path.write_text(json.dumps(s))
    a, b, copy, c = (
        next(r for r in report.discover([runs]) if r.label == k) for k in ("a", "b", "copy", "c")
    )

    def table(*records) -> dict:
        lines = report.speed_table(list(records))
        return {x.split(" | ")[0][3:-1]: x.split(" | ") for x in lines if x.startswith("| `")}

    def number(cell: str) -> float:
        return float(cell.strip(" |").replace(",", ""))

    steps = sum(v[-1] for v in a.env_steps.values()) * 2  # two seeds
    cpu = folders.RunFolder(runs / "a").last_host()[1]["cpu"]
    two = table(a, b)
    assert two["a"][2:6] == two["b"][2:6] == [cpu, "1-2", "2", "2"]
    assert number(two["a"][8]) == round(2 * steps / a.wall[-1])
    shared = table(a, copy)
    assert shared["a"][4] == "2" and number(shared["a"][8]) == round(steps / a.wall[-1])
    (row,) = table(c).values()
    assert row[2:5] == ["X", "2-2", "1"]
    last = sum(v[-1] - v[0] for v in c.env_steps.values()) * 2
    assert number(row[7]) == round(c.wall[-1] - c.wall[0], 2)
    assert number(row[8]) == round(last / (c.wall[-1] - c.wall[0]))


def test_a_sigterm_while_rendering_stops_before_the_next_gait(finished, tmp_path, monkeypatch):
    """Rendering is the report's longest phase: a SIGTERM during one gait stops it there
    (exit 143) instead of rendering every other body first."""
    import os
    import signal
    import types

    from cpgjax import interrupts, replay

    rendered = []

    def one_gait(theta, member, **kw):
        rendered.append(member.label)
        if len(rendered) == 1:  # a second SIGTERM would end the process (os._exit)
            os.kill(os.getpid(), signal.SIGTERM)
        return types.SimpleNamespace(frames=np.zeros((4, 2, 2, 3), np.uint8))

    record = report.discover([finished.parent])[0]
    monkeypatch.setattr(
        report, "gait_runs", lambda records: {"half_cheetah": record, "ant": record}
    )
    monkeypatch.setattr(replay, "replay", one_gait)
    monkeypatch.setattr(replay, "write_strip", lambda path, frames, **kw: path)
    monkeypatch.setattr(replay, "write_video", lambda path, frames, **kw: path)
    monkeypatch.setattr(replay, "headless_gl", lambda: None)
    try:
        code = report.main([str(finished.parent), "--out", str(tmp_path / "rep"), "--no-sweep"])
    finally:
        interrupts.uninstall()
    assert code == 143 and len(rendered) == 1
    assert not (tmp_path / "rep" / "results.md").exists()
