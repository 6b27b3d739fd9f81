"""A training curve from the episode log of `tadpo monitor --episodes FILE`: sr and cp per task category against the
samples the learner had trained on when the episode's policy was published (version x batch_steps).

    python -m benchmarks.training_curve runs/ppo-teacher/episodes.jsonl --batch-steps 4096 \\
        --png docs/img/ppo_teacher_curve.png --json docs/figures/ppo_teacher_curve.json

Episodes are binned by policy version (``--bin`` versions per bin); a bin's sr / cp are the means over the episodes
that ENDED under those versions, as the actors drove them (sampled actions, not the mode), so they lag and undercount
what a mode-action evaluation (`tadpo eval`) of the same weights shows; ``--mode-evals DIR`` marks such evaluations
(files v<VERSION>.json) on the figure. Needs matplotlib for ``--png`` (the bench extra).

``plot_run`` draws a run directory's record (learner/record.py) the same way, for `tadpo plot RUN`.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any


def read_episodes(path: str | Path) -> list[dict[str, Any]]:
    """Episode reports of a JSONL log; a line that is not a JSON object with version and metrics is an error."""
    out = []
    for i, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
            int(e["version"]), dict(e["metrics"])
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}:{i}: not an episode report ({err})") from None
        out.append(e)
    return out


def curve(episodes: list[dict[str, Any]], batch_steps: int, bin_versions: int) -> list[dict[str, Any]]:
    """One row per bin of versions: trained samples at the bin's start, episodes, and sr / cp / return per category
    (and over all)."""
    bins: dict[int, list[dict]] = collections.defaultdict(list)
    for e in episodes:
        bins[int(e["version"]) // bin_versions].append(e)
    rows = []
    for b in sorted(bins):
        eps = bins[b]
        row: dict[str, Any] = {"version": b * bin_versions, "trained_samples": b * bin_versions * batch_steps,
                               "episodes": len(eps)}
        groups = collections.defaultdict(list)
        for e in eps:
            groups[e.get("category") or "all"].append(e)
            if e.get("category"):
                groups["all"].append(e)
        for cat, g in sorted(groups.items()):
            row[cat] = {"episodes": len(g), "sr": sum(e["metrics"].get("sr", 0.0) for e in g) / len(g),
                        "cp": sum(e["metrics"].get("cp", 0.0) for e in g) / len(g),
                        "return": sum(float(e["ret"]) for e in g) / len(g)}
        rows.append(row)
    return rows


def read_mode_evals(directory: str | Path, batch_steps: int) -> list[dict[str, Any]]:
    """`tadpo eval --json` results named v<VERSION>.json: (trained samples, per-category sr / cp) of each."""
    out = []
    for f in Path(directory).glob("v*.json"):
        if not f.stem[1:].isdigit():
            continue
        cats = json.loads(f.read_text())["categories"]
        out.append({"version": int(f.stem[1:]), "trained_samples": int(f.stem[1:]) * batch_steps,
                    **{c: {"sr": v["sr"], "cp": v["cp"], "episodes": v["episodes"]} for c, v in cats.items()}})
    return sorted(out, key=lambda r: r["version"])


def plot(rows: list[dict[str, Any]], path: Path, title: str, mode: list[dict[str, Any]] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = sorted({k for r in rows for k in r if isinstance(r[k], dict)})
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for i, cat in enumerate(cats):
        pts = [(r["trained_samples"] / 1e6, r[cat]) for r in rows if cat in r]
        x = [p[0] for p in pts]
        style = {"color": "k", "lw": 2} if cat == "all" else {"color": f"C{i}"}
        for ax, key in zip(axes, ("sr", "cp")):
            ax.plot(x, [p[1][key] for p in pts], label=cat, **style)
            marks = [(m["trained_samples"] / 1e6, m[cat][key]) for m in mode or [] if cat in m]
            if marks:
                ax.plot([p[0] for p in marks], [p[1] for p in marks], "o", ms=6, mfc="none", color=style["color"],
                        label=f"{cat}, mode action (eval)" if key == "cp" else None)
    for ax, key in zip(axes, ("success rate (sr)", "completion (cp)")):
        ax.set_xlabel("samples trained (millions)")
        ax.set_ylabel(key)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.9, color="k", ls="--", lw=1)
    axes[1].legend(loc="lower right", fontsize=7, ncol=2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def read_run(directory: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """A run directory's record (learner/record.py): config.json, the stats lines and the STUDENT episodes."""
    directory = Path(directory)
    if not (directory / "config.json").is_file():
        raise ValueError(f"{directory}: no config.json (not a run directory, or written before run records)")
    config = json.loads((directory / "config.json").read_text())
    stats_path, episodes_path = directory / "stats.jsonl", directory / "episodes.jsonl"
    stats = [json.loads(x) for x in stats_path.read_text().splitlines() if x.strip()] if stats_path.is_file() else []
    episodes = read_episodes(episodes_path) if episodes_path.is_file() else []
    return config, stats, [e for e in episodes if e.get("role", "student") == "student"]


def plot_run(directory: str | Path, path: Path, bins: int = 40) -> None:
    """`tadpo plot RUN`: the students' episodic return, sr and cp per task category where the env reports them
    (binned by policy version, as ``curve``), and every ``losses/...`` of the stats, against samples trained."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    config, stats, episodes = read_run(directory)
    batch_steps = int(config["learner"]["batch_steps"])
    top = max((int(e["version"]) for e in episodes), default=0)
    rows = curve(episodes, batch_steps, max(1, top // bins + (top % bins > 0)))
    panels = ["return"] + (["sr", "cp"] if any("sr" in e["metrics"] for e in episodes) else [])
    losses = sorted({k for s in stats for k in s if k.startswith("losses/")})[:6]
    cols = 3
    fig, axes = plt.subplots((len(panels) + len(losses) + cols - 1) // cols, cols, squeeze=False,
                             figsize=(12, 3.4 * ((len(panels) + len(losses) + cols - 1) // cols)))
    flat = list(axes.flat)
    _episode_panels(flat[:len(panels)], panels, rows)
    for ax, key in zip(flat[len(panels):], losses):
        pts = [(_trained(s, batch_steps) / 1e6, s[key]) for s in stats if key in s and "trained_steps" in s]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1)
        ax.set_title(key, fontsize=9)
    for ax in flat[len(panels) + len(losses):]:
        ax.axis("off")
    for ax in flat[:len(panels) + len(losses)]:
        ax.set_xlabel("samples trained (millions)", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{Path(directory).name}: {config.get('algo', '?')} on {config.get('env', '?')} "
                 f"({len(episodes)} student episodes, {len(stats)} updates)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _trained(stats_line: dict[str, Any], batch_steps: int) -> int:
    """Samples trained at a stats line on the episodes' scale (version x batch_steps): a run started --init-from a
    checkpoint carries its version on, while its trained_steps count from 0."""
    it = stats_line.get("iteration")
    return int(it) * batch_steps if it is not None else int(stats_line["trained_steps"])


def _episode_panels(axes: list, panels: list[str], rows: list[dict[str, Any]]) -> None:
    cats = sorted({k for r in rows for k in r if isinstance(r[k], dict)})
    for ax, key in zip(axes, panels):
        for i, cat in enumerate(cats):
            pts = [(r["trained_samples"] / 1e6, r[cat][key]) for r in rows if cat in r]
            style = {"color": "k", "lw": 2} if cat == "all" else {"color": f"C{i}"}
            ax.plot([p[0] for p in pts], [p[1] for p in pts], label=cat, **style)
        ax.set_title({"return": "episodic return", "sr": "success rate (sr)", "cp": "completion (cp)"}[key],
                     fontsize=9)
        if key != "return":
            ax.set_ylim(-0.02, 1.02)
    if len(cats) > 1:
        axes[-1].legend(fontsize=7)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", help="JSONL written by `tadpo monitor --episodes FILE`")
    ap.add_argument("--batch-steps", type=int, required=True, help="the run's --batch-steps (samples per version)")
    ap.add_argument("--bin", type=int, default=20, help="policy versions per bin (default 20)")
    ap.add_argument("--title", default="training episodes (sampled actions)")
    ap.add_argument("--mode-evals", metavar="DIR", help="also mark `tadpo eval --json` results DIR/v<VERSION>.json "
                    "(mode action) on the figure")
    ap.add_argument("--png", metavar="FILE", help="write the figure")
    ap.add_argument("--json", metavar="FILE", help="write the rows")
    args = ap.parse_args(argv)
    try:
        rows = curve(read_episodes(args.episodes), args.batch_steps, args.bin)
    except (OSError, ValueError) as err:
        print(f"training_curve: {err}", file=sys.stderr)
        return 2
    for r in rows:
        cells = "  ".join(f"{c} sr {r[c]['sr']:.2f} cp {r[c]['cp']:.2f}" for c in sorted(r) if isinstance(r[c], dict))
        print(f"v{r['version']:>5}  {r['trained_samples'] / 1e6:6.2f} M  {r['episodes']:>4} eps  {cells}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    mode = read_mode_evals(args.mode_evals, args.batch_steps) if args.mode_evals else None
    for m in mode or []:
        cells = "  ".join(f"{c} sr {m[c]['sr']:.2f} cp {m[c]['cp']:.2f}" for c in sorted(m) if isinstance(m[c], dict))
        print(f"v{m['version']:>5}  {m['trained_samples'] / 1e6:6.2f} M  mode eval  {cells}")
    if args.png:
        plot(rows, Path(args.png), args.title, mode)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
