"""The reproduction report: the paper's claims decided from whatever runs exist.

``python -m cpgjax.report PATH... [--out DIR] [--markdown FILE]`` reads every run folder
under the given paths (any folder written by ``python -m cpgjax.run`` or
``python -m cpgjax.study``: its configuration and metrics; its summary once finished,
  all read through :class:`cpgjax.folders.RunFolder`),
and writes ``results.md`` and its figures:

- for every claim of the paper (Figs. 5a, 5b, 6, 7; EA against PI^BB under noise) a row
  per reading (protocol, backend, generations): seeds, mean and 95% interval of the final
  best reward, the interval of the difference where the claim compares two methods, and a
  verdict (reproduced / not reproduced / undecided) by the rule stated beside the table;
  rows under 10 seeds are marked provisional; the paper's number and the authors' logged
  number stand beside ours;
- the strategies table (final reward, reward at equal env steps, seconds per generation),
  the bodies table (Ant, Walker2d) with their rendered gaits, the speed table;
- the CPG inputs (Figs. 2, 3), a reward curve per run, the learned gait (Fig. 4), and a
  noise-robustness sweep under each run's own noise placement.

Nothing is trained; the numbers in the markdown all come from the run files.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

from cpgjax import claims, interrupts

FIGURE = {"nominal_fixed": "fig5a", "nominal": "fig5b", "alternating": "fig6",
          "alternating_noisy": "fig7"}  # fmt: skip
SWEEP = (0.0, 0.025, 0.05, 0.1, 0.2)


@dataclasses.dataclass
class Record:
    """One run folder as the report reads it."""

    folder: Path  # its RunFolder's path
    label: str
    run: object  # its cpgjax.config.RunConfig
    experiment: str
    members: tuple
    best: dict  # strategy -> best [S, G]
    env_steps: dict  # strategy -> [G]
    wall: np.ndarray  # [G]
    summary: object | None  # its cpgjax.folders.Summary, once finished

    @property
    def body(self) -> str:
        return self.members[0].body

    @property
    def versions(self) -> str:
        """The versions that made the run, from its summary or newest checkpoint
        (``mujoco 4.0.1 to generation 410, then mujoco 4.1.0``)."""
        from cpgjax import folders, versions

        return versions.describe(folders.RunFolder(self.folder).versions())

    @property
    def protocol(self):
        return self.members[0].protocol

    @property
    def reading(self) -> str:
        m = self.members[0]
        from cpgjax import experiments

        bits = [self.protocol.name()]
        if own := experiments.own_cpg_sets(m):
            bits.append(f"CPG sets {'+'.join(own)}")
        bits += [self.run.engines, f"{m.generations} gens (window {self.window})"]
        done = next(iter(self.best.values())).shape[1]
        return f"`{self.label}`: " + ", ".join(bits) + ("" if self.summary else f", at {done}")

    @property
    def window(self) -> int:
        return self.run.execution.window

    def final(self, strategy: str) -> np.ndarray:
        """Each seed's final best: the rolling mean (the run's window) at its last generation."""
        from cpgjax import plots

        return plots.rolling_mean(self.best[strategy], self.window)[:, -1]

    def velocity(self, strategy: str) -> np.ndarray | None:
        """Each seed's forward velocity (m/s) of its final best controller in the final
        evaluation, averaged over the run's training CPG sets at its training noise (None:
        unfinished, or a summary without per-seed velocities)."""
        s = self.summary.algorithms.get(strategy) if self.summary else None
        m = next((m for m in self.members if m.strategy == strategy), self.members[0])
        rows = [r for r in (s.evaluation if s else None) or []
                if r["cpg_set"] in m.cpg_sets and r["noise_sigma"] == m.noise_sigma]  # fmt: skip
        if not rows or any("per_seed_velocity" not in r for r in rows):
            return None
        return np.mean([np.asarray(r["per_seed_velocity"], float) for r in rows], axis=0)

    def measure(self, claim) -> dict[str, np.ndarray]:
        """Per-seed values of ``claim``'s measure for each strategy that has them."""
        if claim.measure == "reward":
            return {s: self.final(s) for s in self.best}
        found = {s: self.velocity(s) for s in self.best}
        return {s: v for s, v in found.items() if v is not None}


def discover(paths: list[Path]) -> list[Record]:
    """Every run folder under ``paths`` (:func:`cpgjax.folders.find`), sorted by path."""
    from cpgjax import folders, io

    records = []
    for rf, root in folders.find(paths):
        run = rf.config()
        experiment = rf.experiment(run)
        members = tuple(m for m in run.members if m.experiment == experiment)
        if not members:
            raise io.BadFile(f"{rf.config_file} has no member of experiment {experiment!r}")
        m = rf.metrics()
        # named from the path it was found under (with that path's name when several)
        rel = os.path.relpath(rf.path, root.parent if len(paths) > 1 else root)
        label = rf.path.name if rel == "." else rel
        records.append(Record(rf.path, label, run, experiment, members, m.best, m.env_steps,
                              m.wall, rf.summary()))  # fmt: skip
    return records


def superseded(records: list[Record]) -> set[Path]:
    """The folders of runs that a continuation on another engine (``study --continue-from``)
    has taken as far or further: its first generations are theirs, so it speaks for them in
    the tables of claims and strategies (they stay in the engine check and the list of runs)."""
    found = set()
    for r in records:
        c = r.run.continued_from
        if c is None:
            continue
        source = r.folder.parent.parent / c["engine"] / r.folder.name
        for q in records:
            if q.folder == source and len(q.wall) <= len(r.wall):
                found.add(q.folder)
    return found


# -- tables ---------------------------------------------------------------------------------


def _ci(s: dict | None, fmt: str = ".0f") -> str:
    if s is None or not np.isfinite(s["mean"]):
        return "—"
    half = "" if not np.isfinite(s["ci95"]) else f" ± {s['ci95']:{fmt}}"
    return f"{s['mean']:{fmt}}{half}"


def _one_run(claim, x: dict, fmt: str) -> list[str]:
    """The one-run cells: prediction interval, share on the claimed side, verdict."""
    o = x["one_run"]
    span = (
        "—"
        if not np.isfinite(o["half"])
        else f"{o['mean'] - o['half']:{fmt}} to {o['mean'] + o['half']:{fmt}}"
    )
    what = "pairs of seeds" if claim.b else "seeds"
    return [span, f"{o['as_claimed']} of {o['of']} {what}", o["verdict"]]


def _judged(claim, r: Record, authors: float | None = None, lender: Record | None = None
            ) -> dict | None:  # fmt: skip
    """:func:`cpgjax.claims.judge` on run ``r`` (undecided while the run is unfinished: a
    claim is about the finished run), with the claim's B strategy from ``lender`` if given
    (:func:`_lender`)."""
    found = r.measure(claim)
    if lender is not None and claim.b in (theirs := lender.measure(claim)):
        found[claim.b] = theirs[claim.b]
    x = claims.judge(claim, found, authors=authors)
    if x is not None and (r.summary is None or (lender is not None and lender.summary is None)):
        x["verdict"] = x["one_run"]["verdict"] = "undecided (unfinished)"
    return x


def _lender(claim, r: Record, records: list[Record]) -> Record | None:
    """For a run without the claim's B strategy, the run that trains B as ``r`` would (the
    same essence, :func:`cpgjax.trainer.essence`, of B with its default settings on ``r``'s
    experiment, body, episode, generations, CPG sets, noise, reading and engine; the same
    seeds and window), finished first, then of the same experiment, then furthest along:
    a study trains such a member once, so a reading that changes the EA alone, like the
    authors' fixed-centre mutation, has no PI^BB of its own."""
    if not claim.b or claim.b in r.best:
        return None
    from cpgjax import trainer
    from cpgjax.algorithms import registry

    b = registry.get(claim.b)
    wanted = {
        trainer.essence(
            dataclasses.replace(
                m,
                strategy=b.name,
                settings=b.settings(),
                learn_centres=m.learn_centres and b.learns_centres,  # where B learns them
            )
        )
        for m in r.members
    }

    def same_run(o: Record) -> bool:
        return (o.run.seeds, o.run.seed, o.window) == (r.run.seeds, r.run.seed, r.window)

    found = [o for o in records if o is not r and claim.b in o.best and same_run(o) and any(
        m.strategy == claim.b and trainer.essence(m) in wanted for m in o.members)]  # fmt: skip
    return max(found, default=None, key=lambda o: (
        o.summary is not None, o.experiment == r.experiment, o.best[claim.b].shape[1]))  # fmt: skip


NAMES = {"ea": "EA", "pibb": "PI^BB"}
"""How the tables name the paper's two strategies."""


def _claim_cells(claim, what: str, r: Record, x: dict, fmt: str, lender=None) -> list:
    """A claim row's cells from its figure to its one-run verdict."""
    reading = r.reading
    if lender is not None:
        at = "" if lender.summary else f", at {lender.best[claim.b].shape[1]}"
        reading += f" ({NAMES.get(claim.b, claim.b)} from `{lender.label}`{at})"
    return [claim.figure, what, reading, x["n"], _ci(x["a"], fmt), _ci(x["b"], fmt),
            _ci(x["diff"], fmt), x["verdict"], *_one_run(claim, x, fmt)]  # fmt: skip


def claims_table(records: list[Record], skip=frozenset()) -> list[str]:
    """A row per claim and reading (Half Cheetah runs of the claim's experiment, but the
    folders in ``skip``: they may still lend a strategy to another run's row)."""
    lines = [
        "| Fig. | claim | reading | seeds | EA / A | PI^BB / B | A − B | verdict (mean) | "
        "one run: 95 % prediction | runs as claimed | verdict (one run) | authors' run |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in claims.CLAIMS:
        value, text = claims.AUTHORS.get((c.experiment, c.a), (None, "—"))
        if c.b:  # both of the authors' runs where both are logged, else the one that is
            other = claims.AUTHORS.get((c.experiment, c.b))
            value, text = None, (
                f"{text} against {other[1]}" if other and value else
                f"{NAMES.get(c.a, c.a)} {text}" if value else
                f"{NAMES.get(c.b, c.b)} {other[1]}" if other else "—"
            )  # fmt: skip
        if c.measure != "reward":
            value, text = None, "—"  # the authors' logs hold rewards only
        fmt = ".0f" if c.measure == "reward" else ".2f"
        what = f"{c.text} ({claims.MEASURES[c.measure]})" if c.measure != "reward" else c.text
        rows = []
        for r in records:
            if r.experiment == c.experiment and r.body == "half_cheetah" and r.folder not in skip:
                lender = _lender(c, r, records)
                x = _judged(c, r, authors=value, lender=lender)
                rows += [(r, x, lender)] if x is not None else []
        if not rows:
            lines.append(
                f"| {c.figure} | {what} | no run yet | 0 | | | | undecided | | | | {text} |"
            )
        for r, x, lender in rows:
            inside = x["one_run"]["authors_inside"]
            mark = text if inside is None else f"{text}, {'inside' if inside else 'outside'}"
            cells = [*_claim_cells(c, what, r, x, fmt, lender), mark]
            lines.append("| " + " | ".join(map(str, cells)) + " |")
    return lines


def readings_legend(records: list[Record]) -> list[str]:
    """Each reading the tables name, with its switches, once."""
    seen = dict.fromkeys(r.protocol for r in records)
    if not seen:
        return []
    lines = ["Readings (the switches that differ from the paper's text; `python -m "
             "cpgjax.run --help` says what each does):", "", "| reading | switches |",
             "|---|---|"]  # fmt: skip
    for p in sorted(seen, key=lambda p: p.name()):
        lines.append(f"| {p.name()} | {p.describe()} |")
    return [*lines, ""]


# -- the other tables -----------------------------------------------------------------------


def strategies_table(records: list[Record]) -> list[str]:
    from cpgjax import plots, stats

    lines = []
    for r in records:
        if len(r.best) <= 2:
            continue
        budget = min(s[-1] for s in r.env_steps.values())
        lines += [f"**{r.reading}** (reward at equal env steps: after {budget:,} per seed)", "",
                  "| strategy | seeds | final best | at equal env steps "
                  "| s per generation (last host) |",
                  "|---|---|---|---|---|"]  # fmt: skip
        g0, n = _last_host(r)[0], len(r.wall)  # the generations of the host it is on
        per_gen = (r.wall[-1] - (r.wall[g0 - 1] if g0 else 0.0)) / (n - g0) if n > g0 else np.nan
        for s, best in r.best.items():
            g = int(np.searchsorted(r.env_steps[s], budget))
            equal = plots.rolling_mean(best[:, : g + 1], r.window)[:, -1]
            f = stats.summary(r.final(s))
            cells = [s, f["n"], _ci(f), _ci(stats.summary(equal)), f"{per_gen:.2f} (shared)"]
            lines.append("| " + " | ".join(map(str, cells)) + " |")
        lines.append("")
    return lines


def _same_member(r: Record, m) -> tuple:
    """What makes two members of runs the same but for their engine."""
    fields = ("experiment", "strategy", "body", "steps", "generations", "cpg_sets",
              "noise_sigma", "learn_centres", "protocol", "settings", "network")  # fmt: skip
    return r.run.seeds, r.run.seed, tuple(getattr(m, f) for f in fields)


def engines_table(records: list[Record]) -> list[str]:
    """The same strategy of the same run on two engines (e.g. the C engine and MuJoCo
    Warp): its final best at the generation both reached, and whether the interval of the
    difference holds 0 (agree) or not (differ); a run continued from another engine's
    (``study --continue-from``) shares that engine's generations, so it is left out."""
    from cpgjax import plots, stats

    groups: dict[tuple, dict[str, Record]] = {}
    for r in records:
        if r.run.continued_from is not None:  # its numbers are two engines'
            continue
        for m in r.members:
            groups.setdefault(_same_member(r, m), {}).setdefault(r.run.backend, r)
    lines = []
    for key, by_engine in groups.items():
        if len(by_engine) < 2:
            continue
        s = key[2][1]
        (_, a), (_, b) = sorted(by_engine.items())[:2]
        g = min(a.best[s].shape[1], b.best[s].shape[1])
        fa = plots.rolling_mean(a.best[s][:, :g], a.window)[:, -1]
        fb = plots.rolling_mean(b.best[s][:, :g], b.window)[:, -1]
        d = stats.difference(fa, fb)
        lo, hi = d["mean"] - d["ci95"], d["mean"] + d["ci95"]
        verdict = "undecided" if not np.isfinite(d["ci95"]) else (
            "agree" if lo <= 0 <= hi else "differ")  # fmt: skip
        cells = [f"`{a.label}` ({a.run.backend})", f"`{b.label}` ({b.run.backend})", s, g,
                 _ci(stats.summary(fa)), _ci(stats.summary(fb)), _ci(d), verdict]  # fmt: skip
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    if not lines:
        return []
    head = ("| run | same run | strategy | at generation | first | second | first − second "
            "| verdict |")  # fmt: skip
    return ["The same run on two engines: a strategy's final best (rolling mean) at the "
            "generation both reached; they agree when the 95% interval of the difference "
            "holds 0.", "", head, "|---|---|---|---|---|---|---|---|", *lines, ""]  # fmt: skip


def speeds_table(records: list[Record]) -> list[str]:
    """One policy, three speeds: each alternating policy on each CPG set (its summary)."""
    lines = []
    for r in records:
        if r.summary is None or not r.experiment.startswith("alternating"):
            continue
        for s, a in r.summary.algorithms.items():
            for row in a.evaluation:
                lines.append(
                    f"| {r.reading} | {s} | {row['cpg_set']} | {_num(row['noise_sigma'], '.2f')} | "
                    f"{_num(row['mean_return'])} | {_num(row['mean_velocity'], '.2f')} |"
                )
    if not lines:
        return []
    head = [
        "| run | strategy | CPG set | noise | return | velocity m/s |",
        "|---|---|---|---|---|---|",
    ]
    return [
        "Best policy of each seed on each CPG set (mean over seeds and episodes).",
        "",
        *head,
        *lines,
        "",
    ]


def _num(x, fmt: str = ".0f") -> str:
    """A number of a summary (``null`` is how cpgjax writes NaN) for a table."""
    return "nan" if x is None else format(float(x), fmt)


def bodies_table(records: list[Record], gaits: dict) -> list[str]:
    from cpgjax import stats

    rows = [r for r in records if r.body != "half_cheetah"]
    if not rows:
        return []
    lines = ["| run | body | strategy | seeds | final best |", "|---|---|---|---|---|"]
    for r in rows:
        for s in r.best:
            f = stats.summary(r.final(s))
            lines.append(f"| {r.reading} | {r.body} | {s} | {f['n']} | {_ci(f)} |")
    lines += ["", *body_comparisons(rows)]
    for body, strip in gaits.items():
        lines += [f"![{body} gait]({strip})", ""]
    return lines


def body_comparisons(records: list[Record]) -> list[str]:
    """The paper's EA-against-PI^BB claims judged on other bodies: each run of experiment
    ``{body}_{name}`` against the claims of Half Cheetah's ``name`` that compare the two
    (a reward level, 1200 or 400, does not carry over to another body).  Runs on other
    network settings than their body's own (Walker2d's paper-init runs, whose walkers all
    fall) are left out."""
    from cpgjax import experiments

    lines = []
    for r in records:
        if r.members[0].network != experiments.body_network(r.body):
            continue
        base = r.experiment.removeprefix(f"{r.body}_")
        for c in claims.CLAIMS:
            if c.experiment != base or not c.b or c.measure != "reward":
                continue
            x = _judged(c, r)
            if x is not None:
                cells = _claim_cells(c, c.text, r, x, ".0f")
                lines.append("| " + " | ".join(map(str, cells)) + " |")
    if not lines:
        return []
    head = ["The paper's comparisons of EA and PI^BB on these bodies (the claim of the Half "
            "Cheetah experiment of the same name, on runs with the body's own network "
            "settings; verdicts by the rules of the claims table):",
            "", "| Fig. | claim | run | seeds | EA | PI^BB | EA − PI^BB | verdict (mean) | "
            "one run: 95 % prediction | runs as claimed | verdict (one run) |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    return [*head, *lines, ""]


def _last_host(r: Record) -> tuple[int, str]:
    """The generation from which the host that trained ``r`` last took it over (no earlier
    than the engine it continues), and what computed its physics there: the CPU for the C
    engine, else the accelerator (:meth:`cpgjax.folders.RunFolder.last_host`; its summary's
    device where unrecorded)."""
    from cpgjax import folders

    g0, rec = folders.RunFolder(r.folder).last_host(r.run)
    if rec is None:
        return g0, r.summary.device if r.summary else "—"
    if r.run.backend == "mujoco":
        return g0, str(rec.get("cpu", "?"))
    return g0, str(rec.get("device", "?")).split(": ")[-1]


def _steps_since(r: Record, g0: int, strategies=None) -> float:
    """The env steps of all seeds of ``r`` (of ``strategies``; default all) after generation
    ``g0``."""
    seeds = next(iter(r.best.values())).shape[0]
    return seeds * sum(v[-1] - (v[g0 - 1] if g0 else 0) for k, v in r.env_steps.items()
                       if strategies is None or k in strategies)  # fmt: skip


def _together_steps(runs: list[Record], g0: int) -> float:
    """The env steps simulated for ``runs`` after generation ``g0``, a member they share
    (trained once, so with one curve) counted once."""
    seen, total = set(), 0.0
    for q in runs:
        fresh = [k for k, b in q.best.items() if (k, b.tobytes()) not in seen]
        seen.update((k, q.best[k].tobytes()) for k in fresh)
        total += _steps_since(q, g0, fresh)
    return total


def speed_table(records: list[Record]) -> list[str]:
    """Each run's speed on the host that trained it last: its generations from there on,
    and the env steps per second of the runs timed together with it (one program's runs
    share each physics call, and so the wall times of metrics.csv)."""
    from cpgjax import morphologies

    lines = [
        "| run | backend | device | generations timed | runs timed together | seeds | "
        "episodes per generation | s per generation | env steps/s (those runs) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    ending = []
    hosts = {id(r): _last_host(r) for r in records}
    for r in records:
        g0, device = hosts[id(r)]
        n = len(r.wall)
        if n <= g0:
            continue
        seeds = next(iter(r.best.values())).shape[0]
        seconds = r.wall[-1] - (r.wall[g0 - 1] if g0 else 0.0)
        together = [q for q in records
                    if hosts[id(q)] == hosts[id(r)] and np.array_equal(q.wall, r.wall)]  # fmt: skip
        rate = _together_steps(together, g0) / max(seconds, 1e-9)
        episodes = _steps_since(r, n - 1) / r.members[0].steps  # the last generation's
        if (r.run.backend == "mujoco" and morphologies.get(r.body).terminate_when_unhealthy
                and r.body not in ending):  # fmt: skip
            ending.append(r.body)
        cells = [f"`{r.label}`", r.run.backend, device, f"{g0 + 1}-{n}", len(together), seeds,
                 f"{episodes:.0f}", f"{seconds / (n - g0):.2f}", f"{rate:,.0f}"]  # fmt: skip
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    lines += [
        "",
        "Timed from metrics.csv's wall times (training, compiles included) over the "
        "generations the last host trained; runs timed together shared every one of those "
        "generations' wall times (one program), a member they share counted once.",
    ]
    if ending:
        lines[-1] += (
            f" Env steps count every episode at its full length, but the C engine stops an "
            f"episode of {' or '.join(ending)} where the body falls."
        )
    lines += [
        "",
        "The authors' implementation (a Python loop over `env.step`): about 59 s a generation, "
        "340 env steps/s, measured on the project's 2-core machine.",
        "",
    ]
    return lines


# -- figures and the sweep ---------------------------------------------------------------


def signal_figures(out: Path) -> list[Path]:
    """Figs. 2 and 3: the three CPG sets, and the nominal set with noise 0.05."""
    import jax

    from cpgjax import cpg, plots

    tab = cpg.set_table()
    sig = {
        f"{n} (phi = {cpg.PARAMETER_SETS[n][0] / np.pi:.2f} pi)": np.asarray(
            cpg.set_signal(jax.random.key(0), tab, i, 120).current
        )
        for i, n in enumerate(cpg.SET_NAMES)
    }
    noisy = {
        "nominal, noise sigma 0.05": np.asarray(
            cpg.set_signal(jax.random.key(0), tab, 0, 120, 0.05).current
        )
    }
    plots.cpg_signals(out / "fig2_cpg_signals.png", sig, "CPG input signals (Fig. 2)")
    plots.cpg_signals(out / "fig3_noisy_signal.png", noisy, "Noisy CPG input (Fig. 3)")
    return [out / "fig2_cpg_signals.png", out / "fig3_noisy_signal.png"]


def curve_name(rec: Record) -> str:
    slug = rec.label.replace(os.sep, "_").replace("/", "_")
    return (
        f"{FIGURE[rec.experiment]}_{slug}.png" if rec.experiment in FIGURE else f"curve_{slug}.png"
    )


def noise_sweep(records: list[Record], levels=SWEEP, episodes: int = 5) -> dict:
    """Mean return of each finished alternating run's policies under each noise level, with
    the run's own noise placement."""
    import dataclasses as dc

    import jax

    from cpgjax import evaluate, folders

    res = {}
    for r in records:
        if (
            r.summary is None
            or not r.experiment.startswith("alternating")
            or r.body != "half_cheetah"
        ):
            continue
        rf = folders.RunFolder(r.folder)
        for m in r.members:
            if not rf.params_file(m.strategy).exists():
                continue
            interrupts.check()
            ec = dc.replace(m.eval_config, backend="mujoco")
            theta = jax.numpy.asarray(rf.policy(m.strategy))
            key = jax.random.key(7)
            rows = evaluate.assess(ec, theta, key, episodes=episodes, noise_levels=levels)
            res[f"{r.label}/{m.strategy}"] = {
                "noise": m.protocol.noise,
                **{
                    str(s): float(
                        np.mean([x["mean_return"] for x in rows if x["noise_sigma"] == s])
                    )
                    for s in levels
                },
            }
    return res


def gait_runs(records: list[Record]) -> dict[str, Record]:
    """The run whose gait the report shows for each body: a finished run with EA parameters,
    the paper's alternating_noisy where there is one, else the highest mean final EA best."""
    from cpgjax import folders

    def rank(r: Record) -> tuple[bool, float]:
        return r.experiment == "alternating_noisy", float(np.mean(r.best["ea"][:, -1]))

    chosen: dict[str, Record] = {}
    for r in records:
        if r.summary is not None and folders.RunFolder(r.folder).params_file("ea").exists():
            if r.body not in chosen or rank(r) > rank(chosen[r.body]):
                chosen[r.body] = r
    return chosen


def gaits(records: list[Record], out: Path) -> dict[str, Path]:
    """Fig. 4 and each other body's gait (:func:`gait_runs`): seed 0's EA policy rendered
    through Gymnasium."""
    from cpgjax import replay

    chosen = gait_runs(records)
    written = {}
    for body, r in chosen.items():
        interrupts.check()
        theta, member = replay.load_policy(r.folder, "ea", 0)
        try:
            g = replay.replay(theta, member, steps=min(member.steps, 300), render_every=3)
        except Exception as e:  # no GL context on this machine
            print(
                f"cpgjax.report: gait not rendered ({str(e).splitlines()[0][:120]})",
                file=sys.stderr,
            )
            return written
        name = "fig4_gait" if body == "half_cheetah" else f"gait_{body}"
        written[body] = replay.write_strip(out / f"{name}.png", g.frames, title=f"{r.label} / EA")
        if body == "half_cheetah":
            replay.write_video(out / "gait.gif", g.frames)
    return written


def write(
    paths, out: Path, *, markdown: Path | None = None, sweep: bool = True, render: bool = True
) -> Path:
    """Write every figure and results.md (``markdown``, default ``out/results.md``)."""
    from cpgjax import io, plots

    paths = [Path(p) for p in (paths if isinstance(paths, list | tuple) else [paths])]
    records = discover(paths)
    out.mkdir(parents=True, exist_ok=True)
    markdown = markdown or out / "results.md"
    rel = lambda p: os.path.relpath(p, markdown.parent)  # noqa: E731
    signal_figures(out)
    where = ", ".join(f"`{p}`" for p in paths)
    lines = ["# cpgjax results", "", f"Generated by `python -m cpgjax.report` from the run "
             f"folders under {where}; nothing here is typed by hand.", ""]  # fmt: skip
    taken = superseded(records)
    current = [r for r in records if r.folder not in taken]
    lines += ["## The paper's claims", "", *claims_table(records, taken), "", claims.RULES, "",
              *readings_legend(records)]  # fmt: skip
    figures = []
    for r in records:
        interrupts.check()
        path = out / curve_name(r)
        plots.reward_curve(path, r.best, f"{r.label}: {r.protocol.describe()}", window=r.window)
        figures.append(f"[{r.label}]({rel(path)})")
    if figures:
        lines += ["Reward curves (mean over seeds, 95% band): " + ", ".join(figures), ""]
    speed_lines = speeds_table(records)
    if speed_lines:
        lines += ["## One alternating policy, three speeds", "", *speed_lines]
    engine_lines = engines_table(records)
    if engine_lines:
        lines += ["## One run, two engines", "", *engine_lines]
    strategy_lines = strategies_table(current)
    if strategy_lines:
        lines += ["## Strategies", "", *strategy_lines]
    rendered = gaits(records, out) if render else {}
    body_lines = bodies_table(
        records, {b: rel(p) for b, p in rendered.items() if b != "half_cheetah"}
    )
    if body_lines:
        lines += ["## Other bodies", "", *body_lines]
    lines += ["## Speed", "", *speed_table(records)]
    if sweep:
        res = noise_sweep(records)
        io.write_json(out / "noise_sweep.json", res)
        if res:
            lines += ["## Noise robustness", "",
                      "Mean return over CPG sets, seeds and episodes under noise σ, placed as each run placed it.", "",  # noqa: E501
                      "| policy | placement | " + " | ".join(f"σ {s}" for s in SWEEP) + " |",
                      "|---|---|" + "---|" * len(SWEEP)]  # fmt: skip
            lines += [
                f"| {k} | {v['noise']} | " + " | ".join(f"{v[str(s)]:.0f}" for s in SWEEP) + " |"
                for k, v in res.items()
            ]
            lines.append("")
    if "half_cheetah" in rendered:
        lines += ["## Learned gait (Fig. 4)", "", f"![gait]({rel(rendered['half_cheetah'])})", "",
                  f"[animation]({rel(out / 'gait.gif')})", ""]  # fmt: skip
    lines += [
        "## Runs",
        "",
        "| run | reading | seeds | generations | steps | backend | device | versions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        s = next(iter(r.best.values()))
        m = r.members[0]
        done = f"{s.shape[1]} of {m.generations}"
        cells = [f"`{r.label}`", r.protocol.describe(), s.shape[0], done, m.steps, r.run.engines,
                 r.summary.device if r.summary else "—", r.versions]  # fmt: skip
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return io.write_text(markdown, "\n".join(lines) + "\n")


def main(argv=None) -> int:
    interrupts.install()
    ap = argparse.ArgumentParser(
        prog="python -m cpgjax.report", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("paths", type=Path, nargs="+", help="run folders, or folders holding them")
    ap.add_argument("--out", type=Path, default=None, help="figures (default: FIRST_PATH/report)")
    ap.add_argument(
        "--markdown", type=Path, default=None, help="the markdown (default: OUT/results.md)"
    )
    ap.add_argument("--no-sweep", action="store_true", help="skip the noise-robustness sweep")
    ap.add_argument("--no-render", action="store_true", help="skip rendering the gaits")
    args = ap.parse_args(argv)
    from cpgjax import folders, io, replay

    def body() -> int:
        missing = [p for p in args.paths if not p.exists()]
        if missing:
            raise io.BadFile(f"{missing[0]} does not exist")
        if not folders.find(args.paths):
            where = ", ".join(map(str, args.paths))
            raise io.BadFile(f"no run folders under {where} (no {folders.METRICS_FILE} beside a "
                             f"{folders.CONFIG_FILE})")  # fmt: skip
        if not args.no_render:
            replay.headless_gl()
        out = args.out or args.paths[0] / "report"
        path = write(list(args.paths), out, markdown=args.markdown, sweep=not args.no_sweep,
                     render=not args.no_render)  # fmt: skip
        print(f"report: {path}")
        return 0

    return io.exit_code("cpgjax.report", body)


if __name__ == "__main__":
    sys.exit(main())
