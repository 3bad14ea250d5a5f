"""The reproduction report: figures and ``results.md`` from finished runs, no retraining.

``python -m cpgjax.report RUNS_DIR`` reads every ``RUNS_DIR/<experiment>/`` written by
``python -m cpgjax.run`` (metrics.csv, summary.json, best_params_*.npz) and writes to
``--out`` (default ``RUNS_DIR/report``):

- ``fig2_cpg_signals.png``, ``fig3_noisy_signal.png``: the CPG inputs;
- ``fig5a_nominal_fixed.png``, ``fig5b_nominal.png``, ``fig6_alternating.png``,
  ``fig7_alternating_noisy.png``: reward curves, mean over seeds with 95% bands;
- ``fig4_gait.png`` and ``gait.gif``: the learned gait rendered offscreen (if it renders);
- ``noise_sweep.json``: returns of the trained policies under signal noise 0 ... 0.2;
- ``results.md``: the tables, beside the paper's claims.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

FIGURES = {
    "nominal_fixed": "fig5a",
    "nominal": "fig5b",
    "alternating": "fig6",
    "alternating_noisy": "fig7",
}
PAPER = {
    ("nominal_fixed", "ea"): "below PI^BB",
    ("nominal_fixed", "pibb"): "reference (fixed centres)",
    ("nominal", "ea"): "matches PI^BB, converges later",
    ("nominal", "pibb"): "reference",
    ("alternating", "ea"): "> 1000",
    ("alternating", "pibb"): "stuck near 400",
    ("alternating_noisy", "ea"): "≈ 1200 within 500 generations",
    ("alternating_noisy", "pibb"): "no meaningful locomotion",
}
SWEEP = (0.0, 0.025, 0.05, 0.1, 0.2)


METRICS = {
    "experiment": str,
    "algorithm": str,
    "seed": int,
    "generation": int,
    "best": float,
    "mean": float,
    "env_steps": int,
    "wall_seconds": float,
}


def load_best(run_dir: Path) -> dict[str, np.ndarray]:
    """``{algorithm: best[S, G]}`` from a run's metrics.csv (strictly parsed, complete)."""
    from cpgjax import io

    path = run_dir / "metrics.csv"
    cols = io.read_csv(path, METRICS)
    per: dict[str, dict[int, dict[int, float]]] = {}
    for alg, seed, g, b in zip(
        cols["algorithm"], cols["seed"], cols["generation"], cols["best"], strict=True
    ):
        per.setdefault(alg, {}).setdefault(seed, {})[g] = b
    out = {}
    for alg, seeds in per.items():
        lengths = {len(v) for v in seeds.values()}
        for seed, v in seeds.items():
            if sorted(v) != list(range(1, len(v) + 1)) or len(lengths) != 1:
                raise io.BadFile(
                    f"{path}: {alg} seed {seed} has generations {min(v)}..{max(v)} of "
                    f"{max(lengths)}; expected 1..{max(lengths)} for every seed"
                )
        out[alg] = np.array([[v[g] for g in sorted(v)] for _, v in sorted(seeds.items())])
    return out


def _window(run_dir: Path) -> int:
    """The rolling-mean window the run was made with (its config.json; 20 before it was kept)."""
    from cpgjax import io

    path = run_dir / "config.json"
    w = io.read_json(path).get("window", 20) if path.exists() else 20
    if not isinstance(w, int) or w < 1:
        raise io.BadFile(f"{path}: window={w!r} is not a positive integer")
    return w


def _num(x, fmt: str = ".0f") -> str:
    """A number of a summary (``null`` is how cpgjax writes NaN) for a table."""
    return "nan" if x is None else format(float(x), fmt)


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
    return [
        plots.cpg_signals(out / "fig2_cpg_signals.png", sig, "CPG input signals (Fig. 2)"),
        plots.cpg_signals(out / "fig3_noisy_signal.png", noisy, "Noisy CPG input (Fig. 3)"),
    ]


def noise_sweep(runs: Path, levels=SWEEP, episodes: int = 5) -> dict:
    """Return of the alternating and alternating_noisy policies under each noise level."""
    import jax

    from cpgjax import evaluate, experiments, io

    res = {}
    for exp_name in ("alternating", "alternating_noisy"):
        d = runs / exp_name
        for alg in ("ea", "pibb"):
            p = d / f"best_params_{alg}.npz"
            if not p.exists():
                continue
            ec = experiments.get(exp_name).eval_config(alg, steps=_steps(d), backend="auto")
            rows = evaluate.assess(
                ec,
                jax.numpy.asarray(io.read_npz(p, ("theta",))["theta"]),
                jax.random.key(7),
                episodes=episodes,
                noise_levels=levels,
            )
            res[f"{exp_name}/{alg}"] = {
                str(s): float(np.mean([r["mean_return"] for r in rows if r["noise_sigma"] == s]))
                for s in levels
            }
    return res


def _steps(run_dir: Path) -> int:
    from cpgjax import io

    return int(io.read_json(run_dir / "summary.json")["steps"])


def gait(runs: Path, out: Path) -> list[Path]:
    """Fig. 4: the alternating_noisy EA policy of seed 0, rendered through Gymnasium."""
    from cpgjax import replay

    d = runs / "alternating_noisy"
    if not (d / "best_params_ea.npz").exists():
        d = next((runs / e for e in FIGURES if (runs / e / "best_params_ea.npz").exists()), None)
        if d is None:
            return []
    theta, exp, steps, body = replay.load_policy(d, "ea", 0)
    try:
        r = replay.replay(
            theta,
            exp,
            "ea",
            steps=min(steps, 300),
            cpg_set="nominal",
            render_every=3,
            morphology=body,
        )
    except Exception as e:  # no GL context on this machine
        print(f"cpgjax.report: gait not rendered ({str(e).splitlines()[0][:120]})", file=sys.stderr)
        return []
    return [
        replay.write_strip(out / "fig4_gait.png", r.frames, title=f"{exp} / EA (Fig. 4)"),
        replay.write_video(out / "gait.gif", r.frames),
    ]


def write(runs: Path, out: Path, *, sweep: bool = True, render: bool = True) -> Path:
    """Write every figure and results.md; returns the path of results.md."""
    from cpgjax import io, plots, stats

    out.mkdir(parents=True, exist_ok=True)
    signal_figures(out)
    lines = ["# cpgjax reproduction results", ""]
    meta = None
    table = [
        "| experiment | algorithm | seeds | final best (rolling mean), mean ± 95% CI "
        "| per seed | paper |",
        "|---|---|---|---|---|---|",
    ]
    velocity = []
    for exp, fig in FIGURES.items():
        d = runs / exp
        if not (d / "metrics.csv").exists():
            continue
        summary = io.read_json(d / "summary.json")
        meta = meta or summary
        curves = load_best(d)
        window = _window(d)
        plots.reward_curve(
            out / f"{fig}_{exp}.png", curves, f"{exp}: {summary['description']}", window=window
        )
        for alg, best in curves.items():
            final = plots.rolling_mean(best, window)[:, -1]
            f = stats.summary(final)
            per = ", ".join(f"{x:.0f}" for x in final)
            table.append(
                f"| {exp} | {alg} | {f['n']} of {len(final)} (window {window}) | "
                f"{f['mean']:.0f} ± {f['ci95']:.0f} | {per} | {PAPER.get((exp, alg), '')} |"
            )
            if exp.startswith("alternating"):
                for row in summary["algorithms"][alg]["evaluation"]:
                    velocity.append((exp, alg, row))
    if meta:
        lines += [
            f"Runs: {len(meta['seeds'])} seeds, {meta['generations']} generations of "
            f"{meta['steps']} steps, backend `{meta['backend']}` on {meta['device']}.",
            "",
        ]
    lines += ["## Final best reward per experiment", "", *table, ""]
    lines += ["Figures: " + ", ".join(f"[{f}]({f}_{e}.png)" for e, f in FIGURES.items()), ""]
    if velocity:
        lines += [
            "## One alternating policy, three speeds",
            "",
            "Best policy of each seed on each CPG set (mean over seeds and episodes).",
            "",
            "| experiment | algorithm | CPG set | noise | return | velocity m/s |",
            "|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {e} | {a} | {r['cpg_set']} | {_num(r['noise_sigma'], '.2f')} | "
            f"{_num(r['mean_return'])} | {_num(r['mean_velocity'], '.2f')} |"
            for e, a, r in velocity
        ]
        lines.append("")
    if sweep:
        res = noise_sweep(runs)
        io.write_json(out / "noise_sweep.json", res)
        if res:
            lines += [
                "## Noise robustness",
                "",
                "Mean return over CPG sets, seeds and episodes under signal noise sigma.",
                "",
                "| policy | " + " | ".join(f"σ {s}" for s in SWEEP) + " |",
                "|---|" + "---|" * len(SWEEP),
            ]
            lines += [
                f"| {k} | " + " | ".join(_num(v[str(s)]) for s in SWEEP) + " |"
                for k, v in res.items()
            ]
            lines.append("")
    if render and gait(runs, out):
        lines += ["## Learned gait", "", "![gait](fig4_gait.png)", "", "[animation](gait.gif)", ""]
    return io.write_text(out / "results.md", "\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m cpgjax.report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("runs", type=Path, help="folder holding one run folder per experiment")
    ap.add_argument("--out", type=Path, default=None, help="default: RUNS/report")
    ap.add_argument("--no-sweep", action="store_true", help="skip the noise-robustness sweep")
    ap.add_argument("--no-render", action="store_true", help="skip rendering the gait")
    args = ap.parse_args(argv)
    if not any((args.runs / e / "metrics.csv").exists() for e in FIGURES):
        print(
            f"cpgjax.report: error: no finished runs in {args.runs} (expected "
            f"{', '.join(FIGURES)} subfolders)",
            file=sys.stderr,
        )
        return 2
    from cpgjax import io

    try:
        path = write(
            args.runs,
            args.out or args.runs / "report",
            sweep=not args.no_sweep,
            render=not args.no_render,
        )
    except (io.BadFile, KeyError, TypeError) as e:
        what = f"a run file lacks {e}" if isinstance(e, KeyError) else str(e)
        print(f"cpgjax.report: error: {what}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"cpgjax.report: error: {io.os_error_text(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ncpgjax.report: interrupted", file=sys.stderr)
        return 130
    print(f"report: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
